//! The rig file: `--plant rig:CONFIG.toml` (`docs/rig.md`, `docs/rig.example.toml`).
//!
//! ```toml
//! dt = 0.02                                  # s, the control period: 1/Motive's frame rate or a multiple (1/120 at 120 Hz)
//! channels = 3                               # pressure channels of the actuator; the valve box must say the same
//!
//! [natnet]
//! server = "192.168.0.106"                   # the Motive PC
//! transport = "unicast"                      # or "multicast" (group 239.255.42.99)
//! base_markers = ["1:1", "1:2", "1:3"]       # MODEL:MARKER, β1 β2 β3 counter-clockwise from the tip
//! tip_markers = ["2:1", "2:2", "2:3"]        # or tip_rigid_body = 2
//! calibration_frames = 50
//!
//! [valvebox]
//! address = "192.168.0.50:5005"
//!
//! [limits]
//! p_max = 120                                # kPa: the lower of this and valvebox.p_max is sent
//! rate_limit = 400                           # kPa/s, for the supervisor
//! ```
//!
//! Parsing is strict (unknown fields are errors) and [`RigConfig::validate`] checks every
//! value; each error is one line naming the file and the field, e.g.
//! `rig.toml: natnet.tip_markers: expected 3 ids, got 2`. Units: s, kPa, mm.

use std::net::{Ipv4Addr, SocketAddr};

use serde::{Deserialize, Deserializer};
use softctl_core::Channels;

use super::RigError;
use crate::natnet::{BaseSource, MarkerId, MeasureConfig, NatNetError, PointSource};

/// The box's watchdog period, s (`docs/valvebox.md`): the plant must send a command more
/// often than this, whatever it waits for in between.
pub const WATCHDOG_S: f64 = crate::valvebox::WATCHDOG_US as f64 / 1e6;

/// A whole rig file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Control period, s, in (0, 1]. Default 0.02 (50 Hz). Motive must stream at 1/dt or a
    /// multiple of it (checked at start from the frames' timestamps): `dt = 0.008333333333333333`
    /// (1/120) for Motive's default 120 Hz. Everything recorded through the rig (a dataset,
    /// a model, a run) is at this period; the timeouts below are in seconds, whatever it is.
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// The actuator's pressure channels (chambers), 1 to 8. Default 3. The valve box tells
    /// its own count when the plant starts (docs/valvebox.md); a box with another count is
    /// refused before anything is commanded. The plant reports this count
    /// ([`softctl_core::PlantInfo::channels`]), so a dataset, a model and a controller on
    /// the rig follow it.
    #[serde(default = "three")]
    pub channels: Channels,
    /// Motion capture.
    pub natnet: NatNetConfig,
    /// The valve box.
    pub valvebox: ValveBoxConfig,
    /// Limits for the plant and the supervisor.
    pub limits: Limits,
}

/// How frames reach softctl.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransportKind {
    /// Motive sends frames to softctl's command socket; softctl sends keep-alives.
    Unicast,
    /// Motive multicasts frames to `multicast_group` on `data_port`.
    Multicast,
}

/// `[natnet]`: where Motive is and which markers make the measurement.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NatNetConfig {
    /// The Motive host (required).
    pub server: Ipv4Addr,
    /// Local address to bind. Default 0.0.0.0 (any; multicast needs it).
    #[serde(default = "unspecified")]
    pub local: Ipv4Addr,
    /// `unicast` (default) or `multicast`.
    #[serde(default = "unicast")]
    pub transport: TransportKind,
    /// Multicast group. Default 239.255.42.99 (Motive's).
    #[serde(default = "multicast_group")]
    pub multicast_group: Ipv4Addr,
    /// Address of the local interface that joins the group (the network card facing the
    /// Motive PC; 127.0.0.1 for a server on this host). Default 0.0.0.0: the system's
    /// choice.
    #[serde(default = "unspecified")]
    pub multicast_interface: Ipv4Addr,
    /// Motive's command port. Default 1510.
    #[serde(default = "command_port")]
    pub command_port: u16,
    /// Motive's data port (multicast). Default 1511.
    #[serde(default = "data_port")]
    pub data_port: u16,
    /// The three base markers β1, β2, β3 as `"MODEL:MARKER"` (SampleClient's ModelID and
    /// MarkerID: the rigid body's streaming id and the marker's index in it), counter-
    /// clockwise seen from the tip, β1 where X_A points. Or `base_rigid_body`.
    #[serde(default, deserialize_with = "marker_list")]
    pub base_markers: Option<Vec<MarkerId>>,
    /// A rigid body whose pivot and axes are the actuator frame, instead of base markers.
    #[serde(default)]
    pub base_rigid_body: Option<i32>,
    /// The three tip markers τ1, τ2, τ3 (`"MODEL:MARKER"`); the tip is their centroid. Or
    /// `tip_rigid_body`.
    #[serde(default, deserialize_with = "marker_list")]
    pub tip_markers: Option<Vec<MarkerId>>,
    /// A rigid body whose pivot (plus `tip_offset`) is the tip, instead of tip markers.
    #[serde(default)]
    pub tip_rigid_body: Option<i32>,
    /// Offset of the tip from `tip_rigid_body`'s pivot in the body's frame, mm.
    #[serde(default)]
    pub tip_offset: [f64; 3],
    /// The user's handheld marker (`"MODEL:MARKER"`), a live reference or obstacle source.
    #[serde(default, deserialize_with = "marker_one")]
    pub handheld_marker: Option<MarkerId>,
    /// Frames averaged for the base frame at start. Default 50 (1 s at 50 Hz, 0.42 s at
    /// 120 Hz).
    #[serde(default = "calibration_frames")]
    pub calibration_frames: usize,
    /// Longest wait for a new frame in one step, s; then the step returns a stale
    /// measurement (its `t` does not advance, no tip). Default 0.1.
    #[serde(default = "frame_timeout")]
    pub frame_timeout: f64,
    /// No new frame for this long is a failure of the plant (a frozen stream), s.
    /// Default 1.
    #[serde(default = "lost_after")]
    pub lost_after: f64,
    /// Treat occluded (model-filled) markers as missing. Default true.
    #[serde(default = "yes")]
    pub reject_occluded: bool,
    /// Use the calibrated base frame for every sample. Default true.
    #[serde(default = "yes")]
    pub use_calibrated_base: bool,
    /// A tip farther than this from the actuator frame's origin is refused as a dropout,
    /// mm (a mislabeled or corrupt marker). Default 500.
    #[serde(default = "max_tip_distance")]
    pub max_tip_distance: f64,
}

/// `[valvebox]`: the box of `docs/valvebox.md`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveBoxConfig {
    /// The box's address, `IP:PORT` (required).
    pub address: SocketAddr,
    /// Wait for each status, s. Default 0.02.
    #[serde(default = "reply_timeout")]
    pub reply_timeout: f64,
    /// Commands sent in one step before an unanswering box is a failure. Default 3.
    #[serde(default = "attempts")]
    pub attempts: u32,
    /// Largest set-point sent, kPa, in (0, 241]. Default 241.
    #[serde(default = "p_max")]
    pub p_max: f64,
}

/// `[limits]`: what the plant enforces and the supervisor reads.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Pressure limit, kPa, in (0, 241] (required: say it for each actuator).
    pub p_max: f64,
    /// Largest rate of change of a set-point, kPa/s (the supervisor applies it).
    #[serde(default)]
    pub rate_limit: Option<f64>,
}

fn default_dt() -> f64 {
    softctl_core::DT
}
fn three() -> Channels {
    Channels::THREE
}
fn unspecified() -> Ipv4Addr {
    Ipv4Addr::UNSPECIFIED
}
fn unicast() -> TransportKind {
    TransportKind::Unicast
}
fn multicast_group() -> Ipv4Addr {
    crate::natnet::MULTICAST_GROUP
}
fn command_port() -> u16 {
    crate::natnet::COMMAND_PORT
}
fn data_port() -> u16 {
    crate::natnet::DATA_PORT
}
fn calibration_frames() -> usize {
    50
}
fn frame_timeout() -> f64 {
    0.1
}
fn lost_after() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn max_tip_distance() -> f64 {
    500.0
}
fn reply_timeout() -> f64 {
    0.02
}
fn attempts() -> u32 {
    3
}
fn p_max() -> f64 {
    softctl_core::P_MAX_KPA
}

/// `"MODEL:MARKER"` → a marker id.
///
/// ```
/// use softctl_hw::natnet::MarkerId;
/// use softctl_hw::rig::parse_marker_id;
/// assert_eq!(parse_marker_id("2:3").unwrap(), MarkerId::new(2, 3));
/// let e = parse_marker_id("2-3").unwrap_err();
/// assert_eq!(e.to_string(), "`2-3` is not a marker id MODEL:MARKER (e.g. \"2:1\")");
/// ```
pub fn parse_marker_id(s: &str) -> Result<MarkerId, NatNetError> {
    let bad = || NatNetError::MarkerIdSyntax {
        text: s.to_string(),
    };
    let (m, k) = s.split_once(':').ok_or_else(bad)?;
    let model = m.trim().parse::<i16>().map_err(|_| bad())?;
    let marker = k.trim().parse::<u16>().map_err(|_| bad())?;
    Ok(MarkerId::new(model, marker))
}

fn marker_list<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<MarkerId>>, D::Error> {
    let raw = Option::<Vec<String>>::deserialize(d)?;
    raw.map(|v| {
        v.iter()
            .map(|s| parse_marker_id(s).map_err(serde::de::Error::custom))
            .collect()
    })
    .transpose()
}

fn marker_one<'de, D: Deserializer<'de>>(d: D) -> Result<Option<MarkerId>, D::Error> {
    Option::<String>::deserialize(d)?
        .map(|s| parse_marker_id(&s).map_err(serde::de::Error::custom))
        .transpose()
}

/// A problem with one field: `(field, reason)`.
type Issue = (String, String);

fn issue(field: &str, reason: impl Into<String>) -> Issue {
    (field.to_string(), reason.into())
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), Issue> {
    if v.is_finite() && v > lo && v <= hi {
        Ok(())
    } else {
        Err(issue(field, format!("{v} is not in ({lo}, {hi}] {unit}")))
    }
}

impl RigConfig {
    /// Parses and validates a rig file; `file` names it in every error (`rig.toml`).
    ///
    /// ```
    /// use softctl_hw::rig::RigConfig;
    /// let text = r#"
    ///     [natnet]
    ///     server = "127.0.0.1"
    ///     base_markers = ["1:1", "1:2", "1:3"]
    ///     tip_markers = ["2:1", "2:2"]
    ///     [valvebox]
    ///     address = "127.0.0.1:5005"
    ///     [limits]
    ///     p_max = 120
    /// "#;
    /// let e = RigConfig::from_toml(text, "rig.toml").unwrap_err();
    /// assert_eq!(e.to_string(), "rig.toml: natnet.tip_markers: expected 3 ids, got 2");
    /// ```
    pub fn from_toml(text: &str, file: &str) -> Result<RigConfig, RigError> {
        let config: RigConfig = toml::from_str(text).map_err(|e| {
            let (field, reason) = locate(text, &e);
            RigError::Config {
                file: file.to_string(),
                field,
                reason,
            }
        })?;
        config.validate(file)?;
        Ok(config)
    }

    /// Checks every value; `file` names the configuration in the error.
    pub fn validate(&self, file: &str) -> Result<(), RigError> {
        self.check().map_err(|(field, reason)| RigError::Config {
            file: file.to_string(),
            field,
            reason,
        })
    }

    fn check(&self) -> Result<(), Issue> {
        in_range("dt", self.dt, 0.0, 1.0, "s")?;
        let n = &self.natnet;
        if n.command_port == 0 {
            return Err(issue("natnet.command_port", "must not be 0"));
        }
        if n.transport == TransportKind::Multicast {
            if !n.multicast_group.is_multicast() {
                return Err(issue(
                    "natnet.multicast_group",
                    format!(
                        "{} is not a multicast address (224.0.0.0/4)",
                        n.multicast_group
                    ),
                ));
            }
            if n.data_port == 0 {
                return Err(issue("natnet.data_port", "must not be 0 for multicast"));
            }
        }
        let three = |field: &str, ids: &[MarkerId]| -> Result<(), Issue> {
            if ids.len() != 3 {
                return Err(issue(field, format!("expected 3 ids, got {}", ids.len())));
            }
            if let Some(i) = (1..3).find(|&i| ids[..i].contains(&ids[i])) {
                return Err(issue(field, format!("marker {} is listed twice", ids[i])));
            }
            Ok(())
        };
        match (&n.base_markers, n.base_rigid_body) {
            (Some(ids), None) => three("natnet.base_markers", ids)?,
            (None, Some(_)) => {}
            (Some(_), Some(_)) => {
                return Err(issue(
                    "natnet.base_markers",
                    "give base_markers or base_rigid_body, not both",
                ));
            }
            (None, None) => {
                return Err(issue(
                    "natnet.base_markers",
                    "missing: give the three base markers (or base_rigid_body)",
                ));
            }
        }
        match (&n.tip_markers, n.tip_rigid_body) {
            (Some(ids), None) => {
                three("natnet.tip_markers", ids)?;
                if let Some(base) = &n.base_markers
                    && let Some(id) = ids.iter().find(|id| base.contains(id))
                {
                    return Err(issue(
                        "natnet.tip_markers",
                        format!("marker {id} is also a base marker"),
                    ));
                }
            }
            (None, Some(_)) => {}
            (Some(_), Some(_)) => {
                return Err(issue(
                    "natnet.tip_markers",
                    "give tip_markers or tip_rigid_body, not both",
                ));
            }
            (None, None) => {
                return Err(issue(
                    "natnet.tip_markers",
                    "missing: give the three tip markers (or tip_rigid_body)",
                ));
            }
        }
        if !n.tip_offset.iter().all(|v| v.is_finite()) {
            return Err(issue("natnet.tip_offset", "must be finite (mm)"));
        }
        if !(1..=10_000).contains(&n.calibration_frames) {
            return Err(issue(
                "natnet.calibration_frames",
                format!("{} is not in 1..=10000", n.calibration_frames),
            ));
        }
        in_range("natnet.frame_timeout", n.frame_timeout, 0.0, 0.15, "s")?;
        in_range("natnet.lost_after", n.lost_after, 0.0, 60.0, "s")?;
        if n.lost_after < n.frame_timeout {
            return Err(issue(
                "natnet.lost_after",
                format!(
                    "{} s is shorter than natnet.frame_timeout ({} s)",
                    n.lost_after, n.frame_timeout
                ),
            ));
        }
        in_range(
            "natnet.max_tip_distance",
            n.max_tip_distance,
            0.0,
            10_000.0,
            "mm",
        )?;
        let v = &self.valvebox;
        in_range("valvebox.reply_timeout", v.reply_timeout, 0.0, 0.05, "s")?;
        if !(1..=5).contains(&v.attempts) {
            return Err(issue(
                "valvebox.attempts",
                format!("{} is not in 1..=5", v.attempts),
            ));
        }
        in_range(
            "valvebox.p_max",
            v.p_max,
            0.0,
            softctl_core::P_MAX_KPA,
            "kPa",
        )?;
        // between two applied commands a step waits for a frame and asks for the pressures;
        // the box's watchdog must not see that as silence
        let worst = n.frame_timeout + v.reply_timeout * f64::from(v.attempts + 1);
        if worst >= WATCHDOG_S {
            return Err(issue(
                "natnet.frame_timeout",
                format!(
                    "{} s plus valvebox.reply_timeout × (attempts + 1) = {worst:.3} s reaches the \
                     box's {WATCHDOG_S} s watchdog",
                    n.frame_timeout
                ),
            ));
        }
        in_range(
            "limits.p_max",
            self.limits.p_max,
            0.0,
            softctl_core::P_MAX_KPA,
            "kPa",
        )?;
        if let Some(r) = self.limits.rate_limit {
            in_range("limits.rate_limit", r, 0.0, 1e6, "kPa/s")?;
        }
        Ok(())
    }

    /// The pressure limit the plant sends within: the lower of `limits.p_max` and
    /// `valvebox.p_max`, kPa.
    pub fn p_max(&self) -> f64 {
        self.limits.p_max.min(self.valvebox.p_max)
    }

    /// The measurement's configuration ([`crate::natnet::Measurer`]).
    pub fn measure_config(&self) -> MeasureConfig {
        let n = &self.natnet;
        let base = match (&n.base_markers, n.base_rigid_body) {
            (Some(ids), _) if ids.len() == 3 => BaseSource::Markers([ids[0], ids[1], ids[2]]),
            (_, Some(id)) => BaseSource::RigidBody { id },
            // validate() refuses this; a placeholder keeps the function total
            _ => MeasureConfig::default().base,
        };
        let tip = match (&n.tip_markers, n.tip_rigid_body) {
            (Some(ids), _) => PointSource::Markers(ids.clone()),
            (None, Some(id)) => PointSource::RigidBody {
                id,
                offset: n.tip_offset,
            },
            (None, None) => MeasureConfig::default().tip,
        };
        MeasureConfig {
            base,
            tip,
            handheld: n.handheld_marker.map(|id| PointSource::Markers(vec![id])),
            use_calibrated_base: n.use_calibrated_base,
            reject_occluded: n.reject_occluded,
        }
    }

    /// The file's text: every field, with comments. [`RigConfig::from_toml`] reads it back
    /// to the same configuration.
    pub fn to_toml(&self) -> String {
        let n = &self.natnet;
        let ids = |v: &[MarkerId]| {
            let s: Vec<String> = v.iter().map(|id| format!("\"{id}\"")).collect();
            format!("[{}]", s.join(", "))
        };
        let mut out = String::new();
        out.push_str("# softctl rig file (docs/rig.md). Units: s, kPa, mm.\n");
        out.push_str(&format!("dt = {:?}\n", self.dt));
        out.push_str(&format!(
            "# pressure channels of the actuator; the valve box must have as many\nchannels = {}\n\n[natnet]\n",
            self.channels
        ));
        out.push_str(&format!("server = \"{}\"\n", n.server));
        out.push_str(&format!("local = \"{}\"\n", n.local));
        out.push_str(&format!(
            "transport = \"{}\"\n",
            match n.transport {
                TransportKind::Unicast => "unicast",
                TransportKind::Multicast => "multicast",
            }
        ));
        out.push_str(&format!("multicast_group = \"{}\"\n", n.multicast_group));
        out.push_str(&format!(
            "multicast_interface = \"{}\"\n",
            n.multicast_interface
        ));
        out.push_str(&format!("command_port = {}\n", n.command_port));
        out.push_str(&format!("data_port = {}\n", n.data_port));
        out.push_str("# MODEL:MARKER = rigid body streaming id : marker index (SampleClient's ModelID:MarkerID)\n");
        if let Some(b) = &n.base_markers {
            out.push_str(&format!("base_markers = {}\n", ids(b)));
        }
        if let Some(b) = n.base_rigid_body {
            out.push_str(&format!("base_rigid_body = {b}\n"));
        }
        if let Some(t) = &n.tip_markers {
            out.push_str(&format!("tip_markers = {}\n", ids(t)));
        }
        if let Some(t) = n.tip_rigid_body {
            out.push_str(&format!("tip_rigid_body = {t}\n"));
            out.push_str(&format!(
                "tip_offset = [{:?}, {:?}, {:?}]\n",
                n.tip_offset[0], n.tip_offset[1], n.tip_offset[2]
            ));
        }
        if let Some(h) = n.handheld_marker {
            out.push_str(&format!("handheld_marker = \"{h}\"\n"));
        }
        out.push_str(&format!("calibration_frames = {}\n", n.calibration_frames));
        out.push_str(&format!("frame_timeout = {:?}\n", n.frame_timeout));
        out.push_str(&format!("lost_after = {:?}\n", n.lost_after));
        out.push_str(&format!("reject_occluded = {}\n", n.reject_occluded));
        out.push_str(&format!(
            "use_calibrated_base = {}\n",
            n.use_calibrated_base
        ));
        out.push_str(&format!("max_tip_distance = {:?}\n", n.max_tip_distance));
        let v = &self.valvebox;
        out.push_str("\n[valvebox]\n");
        out.push_str(&format!("address = \"{}\"\n", v.address));
        out.push_str(&format!("reply_timeout = {:?}\n", v.reply_timeout));
        out.push_str(&format!("attempts = {}\n", v.attempts));
        out.push_str(&format!("p_max = {:?}\n", v.p_max));
        out.push_str("\n[limits]\n");
        out.push_str(&format!("p_max = {:?}\n", self.limits.p_max));
        if let Some(r) = self.limits.rate_limit {
            out.push_str(&format!("rate_limit = {r:?}\n"));
        }
        out
    }

    /// A configuration with every default, for a rig at `server` (Motive) and `valvebox`,
    /// the paper's markers (base rigid body 1, tip rigid body 2, markers 1-3 each) and the
    /// pressure limit `p_max` (kPa).
    ///
    /// ```
    /// use softctl_hw::rig::RigConfig;
    /// let c = RigConfig::new("127.0.0.1".parse()?, "127.0.0.1:5005".parse()?, 120.0);
    /// assert!(c.validate("rig.toml").is_ok());
    /// assert_eq!(RigConfig::from_toml(&c.to_toml(), "rig.toml")?, c);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(server: Ipv4Addr, valvebox: SocketAddr, p_max: f64) -> RigConfig {
        RigConfig {
            dt: default_dt(),
            channels: three(),
            natnet: NatNetConfig {
                server,
                local: unspecified(),
                transport: unicast(),
                multicast_group: multicast_group(),
                multicast_interface: unspecified(),
                command_port: command_port(),
                data_port: data_port(),
                base_markers: Some((1..=3).map(|k| MarkerId::new(1, k)).collect()),
                base_rigid_body: None,
                tip_markers: Some((1..=3).map(|k| MarkerId::new(2, k)).collect()),
                tip_rigid_body: None,
                tip_offset: [0.0; 3],
                handheld_marker: None,
                calibration_frames: calibration_frames(),
                frame_timeout: frame_timeout(),
                lost_after: lost_after(),
                reject_occluded: true,
                use_calibrated_base: true,
                max_tip_distance: max_tip_distance(),
            },
            valvebox: ValveBoxConfig {
                address: valvebox,
                reply_timeout: reply_timeout(),
                attempts: attempts(),
                p_max: softctl_core::P_MAX_KPA,
            },
            limits: Limits {
                p_max,
                rate_limit: None,
            },
        }
    }
}

/// The field and the reason of a TOML error, from its byte span: the key on the line the
/// span starts in, under the last `[table]` header above it.
fn locate(text: &str, e: &toml::de::Error) -> (String, String) {
    let reason = e.message().trim().replace('\n', " ");
    let Some(span) = e.span() else {
        return ("(file)".to_string(), reason);
    };
    let before = text.get(..span.start.min(text.len())).unwrap_or(text);
    let line_no = before.matches('\n').count() + 1;
    let mut table = String::new();
    let mut key = None;
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if i + 1 > line_no {
            break;
        }
        if l.starts_with('[') && !l.starts_with("[[") {
            let name = l.trim_start_matches('[');
            if let Some(end) = name.find(']') {
                table = name[..end].trim().to_string();
                key = None;
            }
        } else if i + 1 == line_no
            && let Some((k, _)) = l.split_once('=')
        {
            key = Some(k.trim().trim_matches('"').to_string());
        }
    }
    // an unknown or missing field names itself in the message; the span's key would only
    // repeat it
    let names_itself = reason.starts_with("unknown field") || reason.starts_with("missing field");
    let field = match (table.is_empty(), key) {
        (_, Some(k)) if names_itself && table.is_empty() => k,
        (true, Some(k)) => k,
        (false, Some(k)) if !names_itself => format!("{table}.{k}"),
        (false, _) => table,
        (true, None) => "top level".to_string(),
    };
    (field, format!("{reason} (line {line_no})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
dt = 0.02
[natnet]
server = "127.0.0.1"
base_markers = ["1:1", "1:2", "1:3"]
tip_markers = ["2:1", "2:2", "2:3"]
[valvebox]
address = "127.0.0.1:5005"
[limits]
p_max = 120
rate_limit = 400
"#;

    fn err(text: &str) -> String {
        RigConfig::from_toml(text, "rig.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_minimal_file_takes_the_defaults() {
        let c = RigConfig::from_toml(GOOD, "rig.toml").unwrap();
        assert_eq!(c.natnet.calibration_frames, 50);
        assert_eq!(c.natnet.transport, TransportKind::Unicast);
        assert_eq!(c.natnet.command_port, 1510);
        assert_eq!(c.valvebox.attempts, 3);
        assert_eq!(c.limits.rate_limit, Some(400.0));
        assert!((c.p_max() - 120.0).abs() < 1e-12);
        assert_eq!(c.channels, Channels::THREE);
        let m = c.measure_config();
        assert!(m.validate().is_ok());
        assert_eq!(
            m.base,
            BaseSource::Markers([
                MarkerId::new(1, 1),
                MarkerId::new(1, 2),
                MarkerId::new(1, 3)
            ])
        );
        assert_eq!(RigConfig::from_toml(&c.to_toml(), "x").unwrap(), c);
    }

    #[test]
    fn the_channel_count_is_read_checked_and_written_back() {
        for n in [1, 4, 8] {
            let text = GOOD.replace("dt = 0.02", &format!("dt = 0.02\nchannels = {n}"));
            let c = RigConfig::from_toml(&text, "rig.toml").unwrap();
            assert_eq!(c.channels.get(), n);
            assert!(c.to_toml().contains(&format!("\nchannels = {n}\n")));
            assert_eq!(RigConfig::from_toml(&c.to_toml(), "x").unwrap(), c);
        }
        for (bad, why) in [
            ("0", "0 pressure channels: softctl handles 1 to 8"),
            ("9", "9 pressure channels: softctl handles 1 to 8"),
            ("-1", "channels: "),
            ("\"four\"", "channels: invalid type"),
        ] {
            let e = err(&GOOD.replace("dt = 0.02", &format!("dt = 0.02\nchannels = {bad}")));
            assert!(e.starts_with("rig.toml: channels: "), "{e}");
            assert!(e.contains(why), "{e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn a_120_hz_rig_keeps_its_period_exactly() {
        let text = GOOD.replace("dt = 0.02", "dt = 0.008333333333333333");
        let c = RigConfig::from_toml(&text, "rig.toml").unwrap();
        assert_eq!(c.dt.to_bits(), (1.0f64 / 120.0).to_bits());
        let back = RigConfig::from_toml(&c.to_toml(), "x").unwrap();
        assert_eq!(back.dt.to_bits(), c.dt.to_bits());
        // the timeouts are seconds: the same defaults at any period
        assert_eq!(
            (
                c.natnet.frame_timeout,
                c.natnet.lost_after,
                c.valvebox.reply_timeout
            ),
            (0.1, 1.0, 0.02)
        );
    }

    #[test]
    fn the_documented_example_is_valid() {
        let text = include_str!("../../../../docs/rig.example.toml");
        let c = RigConfig::from_toml(text, "docs/rig.example.toml").unwrap();
        assert!((c.p_max() - 40.0).abs() < 1e-12);
        assert_eq!(c.limits.rate_limit, Some(400.0));
        assert_eq!(c.natnet.server, Ipv4Addr::new(192, 168, 0, 106));
        // and every commented alternative parses too
        let alt = text
            .replace("base_markers =", "# base_markers =")
            .replace("tip_markers =", "# tip_markers =")
            .replace("# base_rigid_body", "base_rigid_body")
            .replace("# tip_rigid_body", "tip_rigid_body")
            .replace("# tip_offset", "tip_offset")
            .replace("# handheld_marker", "handheld_marker");
        let c = RigConfig::from_toml(&alt, "alt.toml").unwrap();
        assert_eq!(
            (c.natnet.base_rigid_body, c.natnet.tip_rigid_body),
            (Some(1), Some(2))
        );
        assert_eq!(c.natnet.handheld_marker, Some(MarkerId::new(3, 1)));
    }

    #[test]
    fn every_error_is_one_line_naming_file_and_field() {
        let cases: &[(&str, &str, &str)] = &[
            (
                r#""2:1", "2:2", "2:3""#,
                r#""2:1", "2:2""#,
                "rig.toml: natnet.tip_markers: expected 3 ids, got 2",
            ),
            (
                r#""2:1", "2:2", "2:3""#,
                r#""2:1", "2:1", "2:3""#,
                "rig.toml: natnet.tip_markers: marker 2:1 is listed twice",
            ),
            (
                r#""2:1", "2:2", "2:3""#,
                r#""2:1", "1:2", "2:3""#,
                "rig.toml: natnet.tip_markers: marker 1:2 is also a base marker",
            ),
            (
                "p_max = 120",
                "p_max = 300",
                "rig.toml: limits.p_max: 300 is not in (0, 241] kPa",
            ),
            (
                "rate_limit = 400",
                "rate_limit = -1",
                "rig.toml: limits.rate_limit: -1 is not in (0, 1000000] kPa/s",
            ),
            ("dt = 0.02", "dt = 0", "rig.toml: dt: 0 is not in (0, 1] s"),
        ];
        for (from, to, want) in cases {
            let text = GOOD.replace(from, to);
            assert_eq!(err(&text), *want, "{text}");
        }
        let e = err(&GOOD.replace(r#""2:1", "2:2", "2:3""#, r#""2:1", "2-2", "2:3""#));
        assert!(
            e.starts_with("rig.toml: natnet.tip_markers: `2-2` is not a marker id"),
            "{e}"
        );
        let e = err(&GOOD.replace("server =", "servr ="));
        assert!(
            e.starts_with("rig.toml: natnet: unknown field `servr`"),
            "{e}"
        );
        let e = err(&GOOD.replace("address = \"127.0.0.1:5005\"", "address = \"box\""));
        assert!(
            e.starts_with("rig.toml: valvebox.address: invalid socket address"),
            "{e}"
        );
        let e = err(&GOOD.replace("p_max = 120\n", ""));
        assert!(
            e.starts_with("rig.toml: limits: missing field `p_max`"),
            "{e}"
        );
        let e = err(&GOOD.replace("[valvebox]\naddress = \"127.0.0.1:5005\"\n", ""));
        assert!(e.contains("missing field `valvebox`"), "{e}");
        let e = err(&GOOD.replace("dt = 0.02", "dt = \"fast\""));
        assert!(e.starts_with("rig.toml: dt: invalid type"), "{e}");
        let e = err(&GOOD.replace(
            "tip_markers = [\"2:1\", \"2:2\", \"2:3\"]",
            "tip_rigid_body = 2\ntip_markers = [\"2:1\", \"2:2\", \"2:3\"]",
        ));
        assert_eq!(
            e,
            "rig.toml: natnet.tip_markers: give tip_markers or tip_rigid_body, not both"
        );
        let e = err(&GOOD.replace("[natnet]", "[natnet]\nframe_timeout = 0.15\n"));
        assert!(
            e.starts_with("rig.toml: natnet.frame_timeout: 0.15 s plus"),
            "{e}"
        );
        assert!(e.ends_with("reaches the box's 0.2 s watchdog"), "{e}");
        let e = err(&GOOD.replace(
            "[natnet]",
            "[natnet]\ntransport = \"multicast\"\nmulticast_group = \"10.0.0.1\"\n",
        ));
        assert_eq!(
            e,
            "rig.toml: natnet.multicast_group: 10.0.0.1 is not a multicast address (224.0.0.0/4)"
        );
        for e in [
            err("garbage = = ="),
            err(""),
            err(&GOOD.replace("[limits]", "[limits]\n[limits]")),
        ] {
            assert!(e.starts_with("rig.toml: ") && !e.contains('\n'), "{e}");
        }
    }
}

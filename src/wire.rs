//! Wire types of `msgs/` (tlroa_msgs) and their CDR encoding.
//!
//! Every struct here mirrors one `msgs/msg/*.msg` field by field, in order:
//! CDR has no field names, so order *is* the format. `tests/wire.rs` parses the
//! `.msg` files and fails when these types drift from them (names, types,
//! order, constants and the actual byte layout).
//!
//! The encoding is what ROS 2 puts on the wire: a 4-byte encapsulation header
//! `00 01 00 00` (CDR, little-endian) followed by the CDR body, aligned
//! relative to the end of the header. Zenoh carries the same bytes.
//!
//! Units are SI (V and A peak, rad, rad/s, s, A/s) as documented per field.

use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// The ROS 2 package the messages belong to.
pub const PACKAGE: &str = "tlroa_msgs";

/// Encapsulation header for CDR little-endian (representation id `00 01`,
/// options `00 00`).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// `builtin_interfaces/Time`: seconds and nanoseconds since the Unix epoch
/// (or of ROS time).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    pub sec: i32,
    /// Always in `0..1_000_000_000` when built by [`Time::from_secs_f64`].
    pub nanosec: u32,
}

impl Time {
    /// From seconds; rounds to the nearest nanosecond, saturates outside the
    /// `i32` range of `sec`, maps NaN to zero (a wire type must not panic).
    pub fn from_secs_f64(seconds: f64) -> Time {
        if seconds.is_nan() {
            return Time::default();
        }
        let total_ns = (seconds * 1e9).round();
        let min_ns = i32::MIN as f64 * 1e9;
        let max_ns = i32::MAX as f64 * 1e9 + 999_999_999.0;
        let total_ns = total_ns.clamp(min_ns, max_ns) as i128;
        let sec = total_ns.div_euclid(1_000_000_000);
        let nanosec = total_ns.rem_euclid(1_000_000_000);
        Time {
            sec: sec.clamp(i32::MIN as i128, i32::MAX as i128) as i32,
            nanosec: nanosec as u32,
        }
    }

    /// To seconds (nanosecond resolution is kept up to about 2^53 ns ≈ 104 days;
    /// beyond that f64 rounds to ~µs, fine for stamps).
    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// Nanoseconds since the epoch (exact).
    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }

    /// From nanoseconds (exact; saturates outside the `i32` range of `sec`).
    pub fn from_nanos(ns: i64) -> Time {
        let sec = ns.div_euclid(1_000_000_000);
        Time {
            sec: sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }

    /// The current wall-clock time (Unix epoch), as ROS 2 stamps it.
    pub fn now() -> Time {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Time {
            sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX),
            nanosec: d.subsec_nanos(),
        }
    }
}

impl From<f64> for Time {
    fn from(seconds: f64) -> Time {
        Time::from_secs_f64(seconds)
    }
}

impl From<Time> for f64 {
    fn from(t: Time) -> f64 {
        t.as_secs_f64()
    }
}

/// `tlroa_msgs/msg/ConverterMeasurement`: one sample of the converter.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ConverterMeasurement {
    /// Sample time.
    pub stamp: Time,
    pub converter_id: String,
    /// PCC voltage in the PLL frame, d axis [V, peak].
    pub v_d: f64,
    /// PCC voltage, q axis [V, peak].
    pub v_q: f64,
    /// Converter current, d axis [A, peak].
    pub i_d: f64,
    /// Converter current, q axis [A, peak].
    pub i_q: f64,
    /// PLL angle [rad], wrapped or unwrapped.
    pub pll_angle: f64,
    /// PLL angular frequency [rad/s], absolute.
    pub pll_frequency: f64,
}

/// `tlroa_msgs/msg/RampMargin`: the margin of one post-fault ramp rate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RampMargin {
    /// Post-fault active-current ramp [A/s].
    pub ramp_rate: f64,
    pub stable_if_cleared_now: bool,
    /// Signed distance of the post-clearing state to the TLRoA boundary,
    /// > 0 inside.
    pub boundary_distance: f64,
    /// [s] until the current stable window closes; NaN if not in one or open
    /// to the horizon.
    pub time_to_window_close: f64,
    /// [s] until the next stable window opens; NaN if in one or none within
    /// the horizon.
    pub time_to_next_window: f64,
}

/// `tlroa_msgs/msg/StabilityMargin`: the assessment of one measurement.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StabilityMargin {
    /// Stamp of the measurement assessed.
    pub stamp: Time,
    pub converter_id: String,
    /// One of the `PHASE_*` constants; see [`Phase`]. Kept as the raw byte so
    /// that a newer peer's unknown phase still decodes.
    pub phase: u8,
    /// One of the `DATA_*` constants; see [`DataStatus`]. Anything but
    /// `DATA_OK` is never stable.
    pub data_status: u8,
    /// [s] since fault inception, 0 when NORMAL.
    pub fault_elapsed: f64,
    /// Estimated PLL angle relative to the grid [rad], in (-π, π].
    pub delta: f64,
    /// Estimated PLL frequency deviation [rad/s].
    pub omega: f64,
    /// Fastest ramp [A/s] stable if cleared now; NaN if none.
    pub recommended_ramp_rate: f64,
    pub ramps: Vec<RampMargin>,
}

impl StabilityMargin {
    pub const PHASE_NORMAL: u8 = 0;
    pub const PHASE_FAULT: u8 = 1;
    pub const PHASE_RECOVERY: u8 = 2;
    pub const PHASE_LOST_SYNC: u8 = 3;
    pub const DATA_OK: u8 = 0;
    pub const DATA_UNTRUSTED: u8 = 1;
    pub const DATA_STALE: u8 = 2;
    pub const DATA_NOT_KNOWN: u8 = 3;

    /// The phase as an enum; `None` for a value this build does not know.
    pub fn phase(&self) -> Option<Phase> {
        Phase::try_from(self.phase).ok()
    }

    /// The data status as an enum; `None` for a value this build does not know.
    pub fn data_status(&self) -> Option<DataStatus> {
        DataStatus::try_from(self.data_status).ok()
    }
}

/// How far the data behind a [`StabilityMargin`] can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum DataStatus {
    /// Fresh data the monitor trusts.
    Ok = StabilityMargin::DATA_OK,
    /// Data arrives but is not trusted yet (start-up, a gap, bad input, a
    /// clock step): never stable.
    Untrusted = StabilityMargin::DATA_UNTRUSTED,
    /// No usable data for the staleness timeout: the phase is the last
    /// known one, never stable.
    Stale = StabilityMargin::DATA_STALE,
    /// The monitor cannot assess the converter (no table for it): never stable.
    NotKnown = StabilityMargin::DATA_NOT_KNOWN,
}

impl From<DataStatus> for u8 {
    fn from(s: DataStatus) -> u8 {
        s as u8
    }
}

impl TryFrom<u8> for DataStatus {
    type Error = u8;
    fn try_from(v: u8) -> Result<DataStatus, u8> {
        match v {
            StabilityMargin::DATA_OK => Ok(DataStatus::Ok),
            StabilityMargin::DATA_UNTRUSTED => Ok(DataStatus::Untrusted),
            StabilityMargin::DATA_STALE => Ok(DataStatus::Stale),
            StabilityMargin::DATA_NOT_KNOWN => Ok(DataStatus::NotKnown),
            other => Err(other),
        }
    }
}

/// The fault phase of [`StabilityMargin::phase`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Phase {
    Normal = StabilityMargin::PHASE_NORMAL,
    Fault = StabilityMargin::PHASE_FAULT,
    Recovery = StabilityMargin::PHASE_RECOVERY,
    /// The PLL slipped a pole: loss of synchronism.
    LostSync = StabilityMargin::PHASE_LOST_SYNC,
}

impl From<Phase> for u8 {
    fn from(p: Phase) -> u8 {
        p as u8
    }
}

impl TryFrom<u8> for Phase {
    type Error = u8;
    fn try_from(v: u8) -> Result<Phase, u8> {
        match v {
            StabilityMargin::PHASE_NORMAL => Ok(Phase::Normal),
            StabilityMargin::PHASE_FAULT => Ok(Phase::Fault),
            StabilityMargin::PHASE_RECOVERY => Ok(Phase::Recovery),
            StabilityMargin::PHASE_LOST_SYNC => Ok(Phase::LostSync),
            other => Err(other),
        }
    }
}

/// `tlroa_msgs/msg/ClearingWindows`: the predicted clearing windows of one
/// ramp-rate setting; clearing at `t ∈ [window_start[k], window_end[k]]`
/// (seconds since inception) re-synchronises.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ClearingWindows {
    pub stamp: Time,
    pub converter_id: String,
    pub fault_inception: Time,
    /// [s] since inception covered by the prediction.
    pub horizon: f64,
    /// [A/s].
    pub ramp_rate: f64,
    /// [s] since fault inception.
    pub window_start: Vec<f64>,
    /// [s] since fault inception.
    pub window_end: Vec<f64>,
}

/// `tlroa_msgs/msg/TlroaBoundary`: the TLRoA boundary of one ramp rate in the
/// (δ, ω) plane.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TlroaBoundary {
    pub converter_id: String,
    /// [A/s].
    pub ramp_rate: f64,
    /// [s].
    pub settle_time: f64,
    /// Lyapunov level c of the initial set.
    pub level: f64,
    /// [rad], closed polygon, first vertex not repeated.
    pub delta: Vec<f64>,
    /// [rad/s].
    pub omega: Vec<f64>,
}

/// A `tlroa_msgs` message: its ROS names and its `.msg` description.
///
/// `FIELDS` lists `(name, type)` in wire order with the `.msg` spelling of the
/// type (`float64`, `string`, `builtin_interfaces/Time`, `RampMargin[]`);
/// `CONSTANTS` lists `(name, type, value)`. `tests/wire.rs` checks both
/// against `msgs/msg/*.msg` and checks `FIELDS` against the serde layout.
pub trait Message: Serialize + DeserializeOwned + Send + 'static {
    /// Type name inside the package, e.g. `ConverterMeasurement`.
    const NAME: &'static str;
    const FIELDS: &'static [(&'static str, &'static str)];
    const CONSTANTS: &'static [(&'static str, &'static str, i64)] = &[];

    /// ROS 2 type, e.g. `tlroa_msgs/msg/ConverterMeasurement`.
    fn ros_type() -> String {
        format!("{PACKAGE}/msg/{}", Self::NAME)
    }

    /// DDS type name as rosidl makes it, e.g.
    /// `tlroa_msgs::msg::dds_::ConverterMeasurement_`.
    fn dds_type() -> String {
        format!("{PACKAGE}::msg::dds_::{}_", Self::NAME)
    }
}

impl Message for ConverterMeasurement {
    const NAME: &'static str = "ConverterMeasurement";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("stamp", "builtin_interfaces/Time"),
        ("converter_id", "string"),
        ("v_d", "float64"),
        ("v_q", "float64"),
        ("i_d", "float64"),
        ("i_q", "float64"),
        ("pll_angle", "float64"),
        ("pll_frequency", "float64"),
    ];
}

impl Message for RampMargin {
    const NAME: &'static str = "RampMargin";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("ramp_rate", "float64"),
        ("stable_if_cleared_now", "bool"),
        ("boundary_distance", "float64"),
        ("time_to_window_close", "float64"),
        ("time_to_next_window", "float64"),
    ];
}

impl Message for StabilityMargin {
    const NAME: &'static str = "StabilityMargin";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("stamp", "builtin_interfaces/Time"),
        ("converter_id", "string"),
        ("phase", "uint8"),
        ("data_status", "uint8"),
        ("fault_elapsed", "float64"),
        ("delta", "float64"),
        ("omega", "float64"),
        ("recommended_ramp_rate", "float64"),
        ("ramps", "RampMargin[]"),
    ];
    const CONSTANTS: &'static [(&'static str, &'static str, i64)] = &[
        ("PHASE_NORMAL", "uint8", Self::PHASE_NORMAL as i64),
        ("PHASE_FAULT", "uint8", Self::PHASE_FAULT as i64),
        ("PHASE_RECOVERY", "uint8", Self::PHASE_RECOVERY as i64),
        ("PHASE_LOST_SYNC", "uint8", Self::PHASE_LOST_SYNC as i64),
        ("DATA_OK", "uint8", Self::DATA_OK as i64),
        ("DATA_UNTRUSTED", "uint8", Self::DATA_UNTRUSTED as i64),
        ("DATA_STALE", "uint8", Self::DATA_STALE as i64),
        ("DATA_NOT_KNOWN", "uint8", Self::DATA_NOT_KNOWN as i64),
    ];
}

impl Message for ClearingWindows {
    const NAME: &'static str = "ClearingWindows";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("stamp", "builtin_interfaces/Time"),
        ("converter_id", "string"),
        ("fault_inception", "builtin_interfaces/Time"),
        ("horizon", "float64"),
        ("ramp_rate", "float64"),
        ("window_start", "float64[]"),
        ("window_end", "float64[]"),
    ];
}

impl Message for TlroaBoundary {
    const NAME: &'static str = "TlroaBoundary";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("converter_id", "string"),
        ("ramp_rate", "float64"),
        ("settle_time", "float64"),
        ("level", "float64"),
        ("delta", "float64[]"),
        ("omega", "float64[]"),
    ];
}

/// One converter's line of a [`FarmSummary`]: its latest margin, condensed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ConverterSummary {
    pub converter_id: String,
    pub phase: u8,
    pub data_status: u8,
    /// Smallest boundary distance over the ramp rates [rad]; NaN if not known.
    pub min_boundary_distance: f64,
    /// Per ramp rate, in `ramp_rates`' order.
    pub stable_if_cleared_now: Vec<bool>,
    /// [A/s]
    pub ramp_rates: Vec<f64>,
    pub recommended_ramp_rate: f64,
    /// [s] until the nearest window closes or opens; NaN if none known.
    pub time_to_next_change: f64,
}

impl ConverterSummary {
    /// Make this the line of `m`, reusing the allocations (the monitor does
    /// it for every margin).
    pub fn update(&mut self, m: &StabilityMargin) {
        let ok = m.data_status == StabilityMargin::DATA_OK;
        if self.converter_id != m.converter_id {
            self.converter_id.clone_from(&m.converter_id);
        }
        self.phase = m.phase;
        self.data_status = m.data_status;
        self.min_boundary_distance = m
            .ramps
            .iter()
            .map(|r| r.boundary_distance)
            .filter(|d| ok && !d.is_nan())
            .fold(f64::NAN, f64::min);
        self.time_to_next_change = m
            .ramps
            .iter()
            .flat_map(|r| [r.time_to_window_close, r.time_to_next_window])
            .filter(|t| ok && !t.is_nan())
            .fold(f64::NAN, f64::min);
        self.stable_if_cleared_now.clear();
        self.stable_if_cleared_now
            .extend(m.ramps.iter().map(|r| ok && r.stable_if_cleared_now));
        self.ramp_rates.clear();
        self.ramp_rates.extend(m.ramps.iter().map(|r| r.ramp_rate));
        self.recommended_ramp_rate = if ok {
            m.recommended_ramp_rate
        } else {
            f64::NAN
        };
    }

    /// The line of a margin.
    pub fn of(m: &StabilityMargin) -> ConverterSummary {
        let mut s = ConverterSummary::default();
        s.update(m);
        s
    }

    /// The line of a margin (as [`ConverterSummary::update`]), spelled out.
    #[cfg(test)]
    fn of_spelled_out(m: &StabilityMargin) -> ConverterSummary {
        let ok = m.data_status == StabilityMargin::DATA_OK;
        let min = m
            .ramps
            .iter()
            .map(|r| r.boundary_distance)
            .filter(|d| ok && !d.is_nan())
            .fold(f64::NAN, f64::min);
        let next = m
            .ramps
            .iter()
            .flat_map(|r| [r.time_to_window_close, r.time_to_next_window])
            .filter(|t| ok && !t.is_nan())
            .fold(f64::NAN, f64::min);
        ConverterSummary {
            converter_id: m.converter_id.clone(),
            phase: m.phase,
            data_status: m.data_status,
            min_boundary_distance: min,
            stable_if_cleared_now: m
                .ramps
                .iter()
                .map(|r| ok && r.stable_if_cleared_now)
                .collect(),
            ramp_rates: m.ramps.iter().map(|r| r.ramp_rate).collect(),
            recommended_ramp_rate: if ok {
                m.recommended_ramp_rate
            } else {
                f64::NAN
            },
            time_to_next_change: next,
        }
    }
}

/// Every converter of one monitor at a glance.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FarmSummary {
    /// The newest measurement stamp behind it.
    pub stamp: Time,
    pub in_fault: u32,
    pub lost_sync: u32,
    pub stale: u32,
    pub not_known: u32,
    /// Sorted by converter id.
    pub converters: Vec<ConverterSummary>,
}

impl FarmSummary {
    /// The summary of the converters' latest margins (any order).
    pub fn of<'a>(margins: impl IntoIterator<Item = &'a StabilityMargin>) -> FarmSummary {
        let mut stamp = Time::default();
        let lines = margins.into_iter().map(|m| {
            if m.stamp.as_nanos() > stamp.as_nanos() {
                stamp = m.stamp;
            }
            ConverterSummary::of(m)
        });
        let mut s = FarmSummary::of_lines(lines.collect::<Vec<_>>());
        s.stamp = stamp;
        s
    }

    /// The summary of converters' lines (any order; the stamp left to the caller).
    pub fn of_lines(mut converters: Vec<ConverterSummary>) -> FarmSummary {
        converters.sort_by(|a, b| a.converter_id.cmp(&b.converter_id));
        let count = |f: &dyn Fn(&ConverterSummary) -> bool| {
            converters.iter().filter(|c| f(c)).count() as u32
        };
        FarmSummary {
            stamp: Time::default(),
            in_fault: count(&|c| c.phase == StabilityMargin::PHASE_FAULT),
            lost_sync: count(&|c| c.phase == StabilityMargin::PHASE_LOST_SYNC),
            stale: count(&|c| c.data_status == StabilityMargin::DATA_STALE),
            not_known: count(&|c| c.data_status == StabilityMargin::DATA_NOT_KNOWN),
            converters,
        }
    }

    /// How often to publish it [s]: 10 Hz, 100 Hz while any converter is in
    /// a fault.
    pub fn period_s(&self) -> f64 {
        if self.in_fault > 0 {
            0.01
        } else {
            0.1
        }
    }
}

impl Message for ConverterSummary {
    const NAME: &'static str = "ConverterSummary";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("converter_id", "string"),
        ("phase", "uint8"),
        ("data_status", "uint8"),
        ("min_boundary_distance", "float64"),
        ("stable_if_cleared_now", "bool[]"),
        ("ramp_rates", "float64[]"),
        ("recommended_ramp_rate", "float64"),
        ("time_to_next_change", "float64"),
    ];
}

impl Message for FarmSummary {
    const NAME: &'static str = "FarmSummary";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("stamp", "builtin_interfaces/Time"),
        ("in_fault", "uint32"),
        ("lost_sync", "uint32"),
        ("stale", "uint32"),
        ("not_known", "uint32"),
        ("converters", "ConverterSummary[]"),
    ];
}

/// Why a payload could not be decoded. Decoding never panics.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("payload of {0} bytes is shorter than the 4-byte encapsulation header")]
    NoHeader(usize),
    #[error("encapsulation {0:02x?} is not CDR little-endian (00 01)")]
    Header([u8; 2]),
    #[error("payload ends inside the message")]
    Truncated,
    #[error("malformed CDR body: {0}")]
    Malformed(String),
    #[error("{0} bytes left over after the message")]
    TrailingBytes(usize),
}

/// Why a message could not be encoded (only for sequences longer than
/// `u32::MAX`, which CDR cannot express).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CDR encoding failed: {0}")]
pub struct EncodeError(String);

/// Encodes `msg` as the bytes ROS 2 puts on the wire: `00 01 00 00` + CDR LE.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(128);
    out.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut out, msg)
        .map_err(|e| EncodeError(e.to_string()))?;
    Ok(out)
}

/// Decodes a payload made by [`encode`] or by a ROS 2 / DDS peer.
///
/// The encapsulation options (last two header bytes) are ignored, and up to 3
/// trailing bytes are accepted as end padding (some DDS implementations pad the
/// payload to a multiple of 4); more trailing data is an error.
pub fn decode<T: DeserializeOwned>(payload: &[u8]) -> Result<T, DecodeError> {
    let (header, body) = match payload.split_first_chunk::<4>() {
        Some((h, b)) => (h, b),
        None => return Err(DecodeError::NoHeader(payload.len())),
    };
    if header[..2] != CDR_LE_HEADER[..2] {
        return Err(DecodeError::Header([header[0], header[1]]));
    }
    let (value, used) =
        cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body).map_err(|e| match e {
            cdr_encoding::Error::Eof => DecodeError::Truncated,
            other => DecodeError::Malformed(other.to_string()),
        })?;
    let rest = body.len().saturating_sub(used);
    if rest > 3 {
        return Err(DecodeError::TrailingBytes(rest));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts by phase and status; nothing untrusted reads stable or has a
    /// distance; sorted by id; the newest stamp.
    #[test]
    fn a_farm_summary_condenses_the_margins() {
        let ramp = |d: f64, stable: bool, close: f64| RampMargin {
            ramp_rate: 28.4e3,
            stable_if_cleared_now: stable,
            boundary_distance: d,
            time_to_window_close: close,
            time_to_next_window: f64::NAN,
        };
        let margin = |id: &str, phase: u8, status: u8, t: f64| StabilityMargin {
            stamp: Time::from_secs_f64(t),
            converter_id: id.into(),
            phase,
            data_status: status,
            recommended_ramp_rate: 28.4e3,
            ramps: vec![ramp(0.5, true, 0.2), ramp(-0.1, false, f64::NAN)],
            ..StabilityMargin::default()
        };
        let ms = [
            margin(
                "wt-2",
                StabilityMargin::PHASE_FAULT,
                StabilityMargin::DATA_OK,
                1.0,
            ),
            margin(
                "wt-1",
                StabilityMargin::PHASE_LOST_SYNC,
                StabilityMargin::DATA_STALE,
                2.0,
            ),
            margin(
                "wt-3",
                StabilityMargin::PHASE_FAULT,
                StabilityMargin::DATA_NOT_KNOWN,
                1.5,
            ),
        ];
        let s = FarmSummary::of(&ms);
        assert_eq!(
            (s.in_fault, s.lost_sync, s.stale, s.not_known),
            (2, 1, 1, 1)
        );
        assert_eq!(s.stamp, Time::from_secs_f64(2.0));
        let ids: Vec<&str> = s
            .converters
            .iter()
            .map(|c| c.converter_id.as_str())
            .collect();
        assert_eq!(ids, ["wt-1", "wt-2", "wt-3"]);
        let ok = &s.converters[1];
        assert_eq!(ok.min_boundary_distance, -0.1);
        assert_eq!(ok.stable_if_cleared_now, [true, false]);
        assert_eq!(ok.time_to_next_change, 0.2);
        for c in [&s.converters[0], &s.converters[2]] {
            assert!(c.min_boundary_distance.is_nan() && c.recommended_ramp_rate.is_nan());
            assert!(c.stable_if_cleared_now.iter().all(|x| !x));
        }
        let back: FarmSummary = decode(&encode(&s).unwrap()).unwrap();
        assert_eq!(format!("{back:?}"), format!("{s:?}"));
        // In place, over another converter's line, it is the same line.
        let mut line = ConverterSummary::of(&ms[1]);
        line.update(&ms[0]);
        assert_eq!(
            format!("{line:?}"),
            format!("{:?}", ConverterSummary::of_spelled_out(&ms[0]))
        );
        assert_eq!(
            (s.period_s(), FarmSummary::default().period_s()),
            (0.01, 0.1)
        );
    }

    #[test]
    fn time_conversions() {
        let t = Time::from_secs_f64(1.5);
        assert_eq!(
            t,
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(t.as_secs_f64(), 1.5);
        let n = Time::from_secs_f64(-0.25);
        assert_eq!(
            n,
            Time {
                sec: -1,
                nanosec: 750_000_000
            }
        );
        assert_eq!(n.as_secs_f64(), -0.25);
        assert_eq!(Time::from_secs_f64(f64::NAN), Time::default());
        assert_eq!(Time::from_secs_f64(1e30).sec, i32::MAX);
        assert_eq!(Time::from_secs_f64(-1e30).sec, i32::MIN);
        assert_eq!(Time::from_secs_f64(f64::INFINITY).sec, i32::MAX);
    }

    #[test]
    fn header_and_round_trip() {
        let m = ConverterMeasurement {
            stamp: Time { sec: 3, nanosec: 4 },
            converter_id: "wt1".into(),
            v_d: 1.0,
            ..Default::default()
        };
        let b = encode(&m).expect("encode");
        assert_eq!(b[..4], CDR_LE_HEADER);
        assert_eq!(decode::<ConverterMeasurement>(&b), Ok(m));
    }

    #[test]
    fn bad_payloads_are_errors() {
        assert_eq!(
            decode::<ConverterMeasurement>(&[0, 1]),
            Err(DecodeError::NoHeader(2))
        );
        assert_eq!(
            decode::<ConverterMeasurement>(&[0, 0, 0, 0, 1, 2, 3, 4]),
            Err(DecodeError::Header([0, 0]))
        );
        let b = encode(&ConverterMeasurement::default()).expect("encode");
        for cut in 4..b.len() {
            assert!(
                decode::<ConverterMeasurement>(&b[..cut]).is_err(),
                "cut {cut}"
            );
        }
        // A string length of 4 GiB must fail fast, not allocate.
        let mut huge = CDR_LE_HEADER.to_vec();
        huge.extend_from_slice(&[0; 8]);
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(
            decode::<ConverterMeasurement>(&huge),
            Err(DecodeError::Truncated)
        );
        let mut tail = b.clone();
        tail.extend_from_slice(&[0; 8]);
        assert_eq!(
            decode::<ConverterMeasurement>(&tail),
            Err(DecodeError::TrailingBytes(8))
        );
    }
}

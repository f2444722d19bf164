//! The Rust wire types must match `msgs/msg/*.msg` exactly.
//!
//! Three checks per message, all driven by the `.msg` files as the source of
//! truth:
//! 1. `Message::FIELDS` / `CONSTANTS` equal the parsed `.msg` (names, types,
//!    order, constant values);
//! 2. a value whose CDR bytes are written *from the `.msg` description* (by an
//!    independent little CDR writer below) decodes into the Rust struct, and
//!    its serde field names and values equal what the `.msg` says — so the
//!    real serialization layout matches, not just the declared list;
//! 3. re-encoding gives the same bytes.
//!
//! Plus: garbage, truncated and hostile payloads are errors, never panics.

use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use tlroa::wire::{
    self, ClearingWindows, ConverterMeasurement, ConverterSummary, DecodeError, FarmSummary,
    Message, RampMargin, StabilityMargin, TlroaBoundary,
};

fn msg_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("msgs/msg")
}

#[derive(Debug, Clone, PartialEq)]
struct MsgSpec {
    fields: Vec<(String, String)>,
    constants: Vec<(String, String, i64)>,
}

/// Parses the subset of the ROS 2 `.msg` grammar we use: `TYPE NAME`,
/// `TYPE NAME=VALUE` (constant), comments and blank lines. Default values and
/// bounded types are rejected so that we notice if they appear.
fn parse_msg(name: &str) -> MsgSpec {
    let path = msg_dir().join(format!("{name}.msg"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let mut spec = MsgSpec {
        fields: vec![],
        constants: vec![],
    };
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (ty, rest) = line
            .split_once(char::is_whitespace)
            .unwrap_or_else(|| panic!("{name}.msg:{}: cannot parse {raw:?}", n + 1));
        let rest = rest.trim();
        assert!(
            !ty.contains('<') && !ty.contains(']') || ty.ends_with("[]"),
            "{name}.msg:{}: bounded/fixed arrays are not supported by the test",
            n + 1
        );
        if let Some((cname, value)) = rest.split_once('=') {
            let value: i64 = value
                .trim()
                .parse()
                .unwrap_or_else(|e| panic!("{name}.msg:{}: constant {value:?}: {e}", n + 1));
            spec.constants
                .push((cname.trim().to_string(), ty.to_string(), value));
        } else {
            assert!(
                !rest.contains(char::is_whitespace),
                "{name}.msg:{}: default values are not supported: {raw:?}",
                n + 1
            );
            spec.fields.push((rest.to_string(), ty.to_string()));
        }
    }
    spec
}

fn rust_spec<M: Message>() -> MsgSpec {
    MsgSpec {
        fields: M::FIELDS
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect(),
        constants: M::CONSTANTS
            .iter()
            .map(|(n, t, v)| (n.to_string(), t.to_string(), *v))
            .collect(),
    }
}

/// A CDR little-endian writer that knows nothing about the Rust types.
struct Cdr(Vec<u8>);

impl Cdr {
    fn align(&mut self, n: usize) {
        while self.0.len() % n != 0 {
            self.0.push(0);
        }
    }
    fn put(&mut self, bytes: &[u8]) {
        self.align(bytes.len().min(8));
        self.0.extend_from_slice(bytes);
    }
    fn string(&mut self, s: &str) {
        self.put(&(s.len() as u32 + 1).to_le_bytes());
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
}

/// Writes a deterministic value for `ty` (seeded by `k`) and returns its JSON.
fn write_value(cdr: &mut Cdr, ty: &str, k: u64) -> Value {
    if let Some(elem) = ty.strip_suffix("[]") {
        let n = 2 + (k % 2) as u32;
        cdr.put(&n.to_le_bytes());
        return Value::Array(
            (0..n as u64)
                .map(|i| write_value(cdr, elem, k * 10 + i))
                .collect(),
        );
    }
    match ty {
        "bool" => {
            cdr.put(&[(k % 2) as u8]);
            json!(k % 2 == 1)
        }
        "uint8" | "byte" => {
            let v = (k % 250) as u8 + 1;
            cdr.put(&[v]);
            json!(v)
        }
        "int8" => {
            let v = -((k % 100) as i8) - 1;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "uint16" => {
            let v = 1000 + k as u16;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "int16" => {
            let v = -1000 - k as i16;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "uint32" => {
            let v = 100_000 + k as u32;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "int32" => {
            let v = -100_000 - k as i32;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "uint64" => {
            let v = (1u64 << 40) + k;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "int64" => {
            let v = -(1i64 << 40) - k as i64;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "float32" => {
            let v = k as f32 + 0.5;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "float64" => {
            let v = k as f64 + 0.25;
            cdr.put(&v.to_le_bytes());
            json!(v)
        }
        "string" => {
            let s = format!("s{k}-Ω");
            cdr.string(&s);
            json!(s)
        }
        "builtin_interfaces/Time" | "builtin_interfaces/Duration" => {
            let sec = 100 + k as i32;
            let nanosec = 1_000 + k as u32;
            cdr.put(&sec.to_le_bytes());
            cdr.put(&nanosec.to_le_bytes());
            json!({"sec": sec, "nanosec": nanosec})
        }
        nested => {
            let name = nested.strip_prefix("tlroa_msgs/").unwrap_or(nested);
            assert!(!name.contains('/'), "unknown type {nested}");
            write_struct(cdr, &parse_msg(name), k)
        }
    }
}

fn write_struct(cdr: &mut Cdr, spec: &MsgSpec, seed: u64) -> Value {
    let mut obj = serde_json::Map::new();
    for (i, (name, ty)) in spec.fields.iter().enumerate() {
        let v = write_value(cdr, ty, seed * 100 + i as u64);
        obj.insert(name.clone(), v);
    }
    Value::Object(obj)
}

fn check<M: Message + std::fmt::Debug>() {
    let from_msg = parse_msg(M::NAME);
    assert_eq!(
        rust_spec::<M>(),
        from_msg,
        "src/wire.rs {} drifted from msgs/msg/{}.msg",
        M::NAME,
        M::NAME
    );

    for seed in [1u64, 2] {
        let mut cdr = Cdr(Vec::new());
        let expected = write_struct(&mut cdr, &from_msg, seed);
        let mut payload = wire::CDR_LE_HEADER.to_vec();
        payload.extend_from_slice(&cdr.0);

        let decoded: M = wire::decode(&payload)
            .unwrap_or_else(|e| panic!("{}: .msg-derived bytes do not decode: {e}", M::NAME));
        let got = serde_json::to_value(&decoded).expect("to json");
        assert_eq!(got, expected, "{}: layout differs from the .msg", M::NAME);
        assert_eq!(
            wire::encode(&decoded).expect("encode"),
            payload,
            "{}: re-encoding differs",
            M::NAME
        );
    }
}

#[test]
fn converter_measurement_matches_msg() {
    check::<ConverterMeasurement>();
}

#[test]
fn ramp_margin_matches_msg() {
    check::<RampMargin>();
}

#[test]
fn stability_margin_matches_msg() {
    check::<StabilityMargin>();
}

#[test]
fn clearing_windows_matches_msg() {
    check::<ClearingWindows>();
}

#[test]
fn tlroa_boundary_matches_msg() {
    check::<TlroaBoundary>();
}

#[test]
fn farm_summary_matches_msg() {
    check::<ConverterSummary>();
    check::<FarmSummary>();
}

/// Every `.msg` is covered by a Rust type and listed in CMakeLists.txt.
#[test]
fn every_msg_is_covered() {
    let known = [
        ConverterMeasurement::NAME,
        RampMargin::NAME,
        StabilityMargin::NAME,
        ClearingWindows::NAME,
        TlroaBoundary::NAME,
        ConverterSummary::NAME,
        FarmSummary::NAME,
    ];
    let cmake = std::fs::read_to_string(msg_dir().join("../CMakeLists.txt")).expect("CMakeLists");
    let mut found: Vec<String> = std::fs::read_dir(msg_dir())
        .expect("msgs/msg")
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "msg").then(|| p.file_stem()?.to_str().map(str::to_owned))?
        })
        .collect();
    found.sort();
    let mut want: Vec<String> = known.iter().map(|s| s.to_string()).collect();
    want.sort();
    assert_eq!(found, want, "msgs/msg/*.msg vs the Rust wire types");
    for name in known {
        assert!(
            cmake.contains(&format!("\"msg/{name}.msg\"")),
            "{name}.msg missing from CMakeLists.txt"
        );
    }
    assert_eq!(
        ConverterMeasurement::dds_type(),
        "tlroa_msgs::msg::dds_::ConverterMeasurement_"
    );
    assert_eq!(
        StabilityMargin::ros_type(),
        "tlroa_msgs/msg/StabilityMargin"
    );
}

fn sample_margin() -> StabilityMargin {
    StabilityMargin {
        stamp: wire::Time::from_secs_f64(12.5),
        converter_id: "wt-07".into(),
        phase: StabilityMargin::PHASE_FAULT,
        data_status: StabilityMargin::DATA_STALE,
        fault_elapsed: 0.08,
        delta: 0.7,
        omega: -3.0,
        recommended_ramp_rate: f64::NAN,
        ramps: vec![
            RampMargin {
                ramp_rate: 10.0,
                stable_if_cleared_now: true,
                boundary_distance: 0.2,
                time_to_window_close: 0.05,
                time_to_next_window: f64::NAN,
            };
            3
        ],
    }
}

/// Every prefix, every single-byte corruption and random garbage: an error
/// or a value, never a panic.
#[test]
fn hostile_payloads_never_panic() {
    let good = wire::encode(&sample_margin()).expect("encode");
    for cut in 0..good.len() {
        let r = wire::decode::<StabilityMargin>(&good[..cut]);
        assert!(r.is_err(), "prefix {cut} decoded: {r:?}");
    }
    for i in 0..good.len() {
        for v in [0x00u8, 0x7f, 0xff] {
            let mut b = good.clone();
            b[i] = v;
            let _ = wire::decode::<StabilityMargin>(&b);
            let _ = wire::decode::<ClearingWindows>(&b);
        }
    }
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for len in 0..400usize {
        let mut b = Vec::with_capacity(len + 4);
        b.extend_from_slice(&wire::CDR_LE_HEADER);
        for _ in 0..len {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            b.push(x as u8);
        }
        let _ = wire::decode::<ConverterMeasurement>(&b);
        let _ = wire::decode::<StabilityMargin>(&b);
        let _ = wire::decode::<ClearingWindows>(&b);
        let _ = wire::decode::<TlroaBoundary>(&b);
    }
    // Sequence count 0xffff_ffff of RampMargin: fails fast on end of input.
    let mut b = wire::encode(&StabilityMargin::default()).expect("encode");
    let n = b.len();
    b[n - 4..].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(
        wire::decode::<StabilityMargin>(&b),
        Err(DecodeError::Truncated)
    );
    // Big-endian CDR (00 00) is not what ROS 2 sends here.
    let mut be = good.clone();
    be[1] = 0;
    assert_eq!(
        wire::decode::<StabilityMargin>(&be),
        Err(DecodeError::Header([0, 0]))
    );
}

#[test]
fn nan_survives_the_wire() {
    let m = sample_margin();
    let back: StabilityMargin = wire::decode(&wire::encode(&m).expect("encode")).expect("decode");
    assert!(back.recommended_ramp_rate.is_nan());
    assert!(back.ramps[0].time_to_next_window.is_nan());
    assert_eq!(back.ramps.len(), 3);
    assert_eq!(back.phase(), Some(wire::Phase::Fault));
    assert_eq!(back.data_status(), Some(wire::DataStatus::Stale));
}

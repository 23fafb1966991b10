//! The decoder against real Motive 2.1 packets (NatNet 3.0) and the values NaturalPoint's
//! SampleClient printed for the same session (`shared/natnet/`, read at test time).
//!
//! SampleClient prints metres with `%.2f`, so decoded positions must lie within half a
//! unit of the last digit (0.005) of what it printed; ids, counts, flags, frame numbers,
//! names and version strings must match exactly. The python_natnet project's own tests
//! give the same packets' values to 7 digits; they are checked too (tolerance 1e-6).

#![allow(
    clippy::float_cmp,
    reason = "a marker set and the labeled markers carry the same f32 bytes: bit equality"
)]

use std::collections::BTreeMap;

use softctl_hw::natnet::{
    ConnectRequest, DataSet, Decoder, EchoRequest, EchoResponse, Frame, MarkerId, MeasureConfig,
    Measurer, Message, MessageKind, ModelDef, ServerInfo, Version, measure::Dropout,
};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/natnet/");

/// Half of SampleClient's last printed digit, plus f32 → decimal slack.
const PRINT_TOL: f64 = 0.005 + 1e-6;

fn packet(name: &str) -> Vec<u8> {
    let path = format!("{DIR}{name}");
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn decode(name: &str) -> Message {
    Decoder::new(Version::V3_0)
        .unwrap()
        .decode(&packet(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn sample_client() -> Vec<String> {
    std::fs::read_to_string(format!("{DIR}SampleClient_output.txt"))
        .unwrap()
        .lines()
        .map(|l| l.trim_end().to_string())
        .collect()
}

fn server_info() -> ServerInfo {
    match decode("serverinfo_packet_v3.bin") {
        Message::ServerInfo(s) => s,
        other => panic!("{other:?}"),
    }
}

fn model_def() -> ModelDef {
    match decode("modeldef_packet_v3.bin") {
        Message::ModelDef(m) => m,
        other => panic!("{other:?}"),
    }
}

fn frame(name: &str) -> Frame {
    match decode(name) {
        Message::FrameOfData(f) => *f,
        other => panic!("{other:?}"),
    }
}

/// `printed` is a SampleClient number; `value` must round to it.
fn near(value: f64, printed: &str, what: &str) {
    let p: f64 = printed
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("{what}: {printed:?}"));
    assert!(
        (value - p).abs() <= PRINT_TOL,
        "{what}: decoded {value}, SampleClient printed {printed}"
    );
}

fn near3(value: [f32; 3], printed: &[&str], what: &str) {
    assert_eq!(printed.len(), 3, "{what}: {printed:?}");
    for (v, p) in value.iter().zip(printed) {
        near(f64::from(*v), p, what);
    }
}

/// The text after `key` on the first line that starts with it.
fn after<'a>(lines: &'a [String], key: &str) -> &'a str {
    lines
        .iter()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or_else(|| panic!("no line starting {key:?}"))
        .trim()
}

/// `[k=v, k=v]` groups of a SampleClient line as a map.
fn fields(line: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut last = String::new();
    for group in line.split('[').skip(1) {
        let group = group.split(']').next().unwrap_or_default();
        for kv in group.split(',') {
            let kv = kv.trim();
            if let Some((k, v)) = kv.split_once('=') {
                last = k.trim().to_string();
                out.insert(last.clone(), v.trim().to_string());
            } else if let Some(value) = out.get_mut(&last) {
                // `pos=x,y,z`: the y and z follow the commas.
                value.push(',');
                value.push_str(kv);
            }
        }
    }
    out
}

#[test]
fn every_packet_decodes_as_its_file_says() {
    let cases = [
        ("connect_packet_v3.bin", MessageKind::Connect),
        ("discovery_packet_v3.bin", MessageKind::Discovery),
        ("echorequest_packet_v3.bin", MessageKind::EchoRequest),
        ("echoresponse_packet_v3.bin", MessageKind::EchoResponse),
        (
            "mocapframe_packet_occluded_v3.bin",
            MessageKind::FrameOfData,
        ),
        ("mocapframe_packet_v3.bin", MessageKind::FrameOfData),
        ("modeldef_packet_v3.bin", MessageKind::ModelDef),
        (
            "requestmodeldef_packet_v3.bin",
            MessageKind::RequestModelDef,
        ),
        ("serverinfo_packet_v3.bin", MessageKind::ServerInfo),
    ];
    let mut bins: Vec<String> = std::fs::read_dir(DIR)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".bin"))
        .collect();
    bins.sort();
    let listed: Vec<&str> = cases.iter().map(|c| c.0).collect();
    assert_eq!(bins, listed, "a packet file without a case");
    for (name, kind) in cases {
        // Strict and lenient agree on real packets: nothing is left over anywhere.
        let strict = decode(name);
        let lenient = Decoder::new(Version::V3_0)
            .unwrap()
            .lenient()
            .decode(&packet(name))
            .unwrap();
        assert_eq!(strict.kind(), kind, "{name}");
        assert_eq!(strict, lenient, "{name}");
    }
}

#[test]
fn server_info_matches_sample_client() {
    let s = server_info();
    let log = sample_client();
    // "Application: Motive (ver. 2.1.0.0)"
    assert_eq!(
        after(&log, "Application:"),
        format!("{} (ver. {})", s.application_name, s.application_version)
    );
    assert_eq!(after(&log, "NatNet Version:"), s.natnet_version.to_string());
    // The NatNetLib log line names the same host application and version.
    assert!(log.iter().any(|l| l.contains(&format!(
        "HostApp: {}  HostVer: {}",
        s.application_name, s.application_version
    ))));
    assert_eq!(s.application_version, Version::new(2, 1, 0, 0));
    assert_eq!(s.natnet_version, Version::V3_0);
    // Not printed by SampleClient; from the bytes (README: unicast/multicast defaults).
    assert_eq!(s.high_res_clock_frequency, 3_312_787);
    assert_eq!(s.data_port, 1511);
    assert!(s.multicast);
    assert_eq!(s.multicast_group.to_string(), "239.255.42.99");
}

#[test]
fn model_def_matches_sample_client() {
    let m = model_def();
    let log = sample_client();
    let start = log
        .iter()
        .position(|l| l.contains("Received 3 Data Descriptions"))
        .unwrap();
    let block = &log[start..start + 30];
    assert_eq!(m.datasets.len(), 3);
    for (i, d) in m.datasets.iter().enumerate() {
        let line = format!("Data Description # {i} (type={})", d.type_id());
        assert!(block.contains(&line), "{line}");
    }
    let DataSet::RigidBody(rb) = &m.datasets[0] else {
        panic!("{:?}", m.datasets[0])
    };
    assert_eq!(after(block, "RigidBody Name :"), rb.name);
    assert_eq!(after(block, "RigidBody ID :"), rb.id.to_string());
    assert_eq!(
        after(block, "RigidBody Parent ID :"),
        rb.parent_id.to_string()
    );
    let offset: Vec<&str> = after(block, "Parent Offset :").split(',').collect();
    near3(rb.offset, &offset, "parent offset");
    let positions: Vec<&String> = block
        .iter()
        .filter(|l| l.trim_start().starts_with("Position:"))
        .collect();
    assert_eq!(rb.markers.len(), 5);
    assert_eq!(positions.len(), rb.markers.len());
    for (k, (marker, line)) in rb.markers.iter().zip(positions).enumerate() {
        let p: Vec<&str> = line
            .trim()
            .trim_start_matches("Position:")
            .split(',')
            .collect();
        near3(marker.position, &p, &format!("rigid body marker {k}"));
        assert_eq!(marker.required_label, 0);
        assert_eq!(marker.name, None, "NatNet 3.0 carries no marker names");
    }
    for (d, names) in m.datasets[1..].iter().zip([
        ["Marker1", "Marker2", "Marker3", "Marker4", "Marker5"],
        [
            "RaceQuad_1",
            "RaceQuad_2",
            "RaceQuad_3",
            "RaceQuad_4",
            "RaceQuad_5",
        ],
    ]) {
        let DataSet::MarkerSet(ms) = d else {
            panic!("{d:?}")
        };
        let header = format!("MarkerSet Name : {}", ms.name);
        let at = block.iter().position(|l| *l == header).unwrap();
        assert_eq!(ms.marker_names, names);
        assert_eq!(&block[at + 1..at + 6], &names.map(String::from));
    }
    assert_eq!(m.rigid_body_named("RaceQuad").unwrap().id, 2);
    assert_eq!(m.marker_set("all").unwrap().marker_names.len(), 5);
}

/// The SampleClient lines of the frame with `FrameID : number`.
fn frame_block(log: &[String], number: i32) -> Vec<String> {
    let head = format!("FrameID : {number}");
    let start = log.iter().position(|l| *l == head).unwrap();
    let len = log[start + 1..]
        .iter()
        .position(|l| l.starts_with("FrameID :"))
        .unwrap_or(log.len() - start - 1);
    log[start..=start + len].to_vec()
}

#[test]
fn frame_matches_sample_client() {
    let f = frame("mocapframe_packet_v3.bin");
    let s = server_info();
    let log = sample_client();
    let block = frame_block(&log, f.frame_number);
    assert_eq!(f.frame_number, 162_734);
    assert_eq!(
        log.iter().filter(|l| l.starts_with("FrameID :")).count(),
        251
    );

    near(
        f.timing.timestamp,
        after(&block, "Timestamp :"),
        "timestamp",
    );
    let ms = |key: &str| {
        after(&block, key)
            .trim_end_matches("milliseconds")
            .trim()
            .to_string()
    };
    near(
        f.timing.software_latency(&s).unwrap() * 1e3,
        &ms("Software latency :"),
        "software latency",
    );
    near(
        f.timing.system_latency(&s).unwrap() * 1e3,
        &ms("System latency :"),
        "system latency",
    );
    assert_eq!(after(&block, "Timecode :"), f.timing.timecode_string());

    // Other (unlabeled) markers.
    assert_eq!(
        after(&block, "Other Markers [Count="),
        format!("{}]", f.other_markers.len())
    );
    for (k, m) in f.other_markers.iter().enumerate() {
        let line = after(&block, &format!("Other Marker {k} :"));
        let p: Vec<&str> = line.split_whitespace().collect();
        near3(*m, &p, &format!("other marker {k}"));
    }

    // Rigid bodies: the header line, then the values two lines below.
    assert_eq!(
        after(&block, "Rigid Bodies [Count="),
        format!("{}]", f.rigid_bodies.len())
    );
    let rb = &f.rigid_bodies[0];
    let at = block
        .iter()
        .position(|l| l.starts_with("Rigid Body [ID="))
        .unwrap();
    let hdr = fields(&block[at].replace("  ", ","));
    assert_eq!(hdr["ID"], rb.id.to_string());
    near(f64::from(rb.mean_error), &hdr["Error"], "rigid body error");
    assert_eq!(hdr["Valid"], u8::from(rb.tracking_valid()).to_string());
    let v: Vec<&str> = block[at + 2].split_whitespace().collect();
    assert_eq!(v.len(), 7);
    near3(rb.position, &v[..3], "rigid body position");
    for (q, p) in rb.orientation.iter().zip(&v[3..]) {
        near(f64::from(*q), p, "rigid body orientation");
    }

    assert_eq!(
        after(&block, "Skeletons [Count="),
        format!("{}]", f.skeletons.len())
    );

    // Labeled markers, in frame order.
    assert_eq!(
        after(&block, "Labeled Markers [Count="),
        format!("{}]", f.labeled_markers.len())
    );
    let lines: Vec<&String> = block
        .iter()
        .filter(|l| l.starts_with("Labeled Marker [ModelID="))
        .collect();
    assert_eq!(lines.len(), f.labeled_markers.len());
    for (m, line) in f.labeled_markers.iter().zip(lines) {
        let kv = fields(line);
        assert_eq!(kv["ModelID"], m.id.model.to_string(), "{line}");
        assert_eq!(kv["MarkerID"], m.id.marker.to_string(), "{line}");
        assert_eq!(kv["Occluded"], u8::from(m.occluded()).to_string(), "{line}");
        assert_eq!(
            kv["PCSolved"],
            u8::from(m.point_cloud_solved()).to_string(),
            "{line}"
        );
        assert_eq!(
            kv["ModelSolved"],
            u8::from(m.model_solved()).to_string(),
            "{line}"
        );
        near(f64::from(m.size), &kv["size"], "marker size");
        let p: Vec<&str> = kv["pos"].split(',').collect();
        near3(m.position, &p, line);
    }
    assert_eq!(
        after(&block, "Force Plate [Count="),
        format!("{}]", f.force_plates.count())
    );
    assert_eq!(
        after(&block, "Device [Count="),
        format!("{}]", f.devices.count())
    );
}

#[test]
fn frame_matches_python_natnet_to_seven_digits() {
    // tests/test_MocapFrameMessage.py of python_natnet, the project that captured these.
    let f = frame("mocapframe_packet_v3.bin");
    let close = |a: &[f32], b: &[f64]| {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((f64::from(*x) - y).abs() < 1e-6, "{a:?} vs {b:?}");
        }
    };
    assert!(f.marker_sets.is_empty());
    assert_eq!(f.other_markers.len(), 5);
    close(&f.other_markers[0], &[0.1272162, 1.5050275, -0.8858284]);
    close(&f.other_markers[4], &[0.3213989, 1.4146513, -0.7529538]);
    let rb = f.rigid_body(2).unwrap();
    close(&rb.position, &[0.1744466, 1.4471314, -0.7343040]);
    close(
        &rb.orientation,
        &[-0.05459423, 0.5099482, 0.04370357, -0.8573577],
    );
    close(&[rb.mean_error], &[0.0005152203]);
    assert!(rb.tracking_valid());
    let m0 = f.labeled_marker(MarkerId::new(2, 1)).unwrap();
    close(&m0.position, &[0.1272162, 1.5050275, -0.8858284]);
    close(&[m0.size, m0.residual], &[0.02143982, 0.0002074828]);
    assert_eq!(m0.params, 10);
    assert!(m0.has_model() && !m0.unlabeled() && !m0.active());
    let m5 = f.labeled_marker(MarkerId::new(0, 50007)).unwrap();
    close(&m5.position, &[0.1708117, 1.5076591, -0.8402346]);
    close(&[m5.size, m5.residual], &[0.02015734, 0.0005593782]);
    assert_eq!(m5.params, 18);
    assert!(!m5.has_model() && m5.unlabeled());
    assert_eq!((f.timing.timecode, f.timing.timecode_subframe), (0, 0));
    assert!((f.timing.timestamp - 1356.117).abs() < 1e-3);
    assert_eq!(f.timing.camera_mid_exposure, 1_416_497_730_518);
    assert_eq!(f.timing.camera_data_received, 1_416_497_745_808);
    assert_eq!(f.timing.transmit, 1_416_497_748_722);
    assert_eq!(f.params, 0);
    assert!(!f.is_recording() && !f.tracked_models_changed());
}

#[test]
fn occluded_frame_decodes_consistently() {
    // Frame 269007 is not in SampleClient's log (another session): checked for internal
    // consistency. Its marker set "FakeTree" lists the five markers of rigid body 7; in
    // the labeled markers, marker 1 is missing and marker 2 is flagged occluded.
    let f = frame("mocapframe_packet_occluded_v3.bin");
    assert_eq!(f.frame_number, 269_007);
    let names: Vec<&str> = f.marker_sets.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["FakeTree", "all"]);
    assert_eq!(f.marker_sets[0].markers, f.marker_sets[1].markers);
    assert!(f.other_markers.is_empty());
    assert_eq!(f.rigid_bodies.len(), 1);
    assert_eq!(f.rigid_bodies[0].id, 7);
    assert!(f.rigid_bodies[0].tracking_valid());
    let ids: Vec<MarkerId> = f.labeled_markers.iter().map(|m| m.id).collect();
    assert_eq!(
        ids,
        (2..=5).map(|k| MarkerId::new(7, k)).collect::<Vec<_>>()
    );
    let occluded: Vec<bool> = f.labeled_markers.iter().map(|m| m.occluded()).collect();
    assert_eq!(occluded, [true, false, false, false]);
    for m in &f.labeled_markers {
        // Labeled marker k of model 7 is the marker set's marker k − 1.
        assert_eq!(
            m.position,
            f.marker_sets[0].markers[usize::from(m.id.marker) - 1]
        );
    }
    assert!((f.timing.timestamp - 8966.9).abs() < 1e-9);
    assert!(f.timing.transmit > f.timing.camera_data_received);
    assert!(f.timing.camera_data_received > f.timing.camera_mid_exposure);
}

#[test]
fn handshake_messages_decode() {
    for name in ["connect_packet_v3.bin", "discovery_packet_v3.bin"] {
        let c = match decode(name) {
            Message::Connect(c) | Message::Discovery(c) => c,
            other => panic!("{other:?}"),
        };
        assert_eq!(c, ConnectRequest::natnet_lib(Version::V3_0), "{name}");
    }
    assert_eq!(
        decode("echorequest_packet_v3.bin"),
        Message::EchoRequest(EchoRequest {
            client_timestamp: 0x109a_664e
        })
    );
    let Message::EchoResponse(EchoResponse {
        request_timestamp,
        server_timestamp,
    }) = decode("echoresponse_packet_v3.bin")
    else {
        panic!()
    };
    // The response echoes the request; the server stamp is in the frames' clock (the
    // frame of this session was transmitted at 1_416_497_748_722 ticks).
    assert_eq!(request_timestamp, 0x109a_664e);
    assert_eq!(server_timestamp, 0x0149_cde4_8504);
    assert_eq!(
        decode("requestmodeldef_packet_v3.bin"),
        Message::RequestModelDef
    );
}

#[test]
fn re_encoding_gives_the_same_bytes() {
    let v = Version::V3_0;
    for name in [
        "connect_packet_v3.bin",
        "discovery_packet_v3.bin",
        "echorequest_packet_v3.bin",
        "echoresponse_packet_v3.bin",
        "mocapframe_packet_occluded_v3.bin",
        "mocapframe_packet_v3.bin",
        "modeldef_packet_v3.bin",
        "requestmodeldef_packet_v3.bin",
    ] {
        assert_eq!(decode(name).to_datagram(v).unwrap(), packet(name), "{name}");
    }
    // SERVERINFO: Motive leaves stale memory after the name's NUL in its 256-byte field
    // (here: the tail of a MODELDEF); the encoder pads with zeros. Everything else is
    // byte-identical.
    let original = packet("serverinfo_packet_v3.bin");
    let again = decode("serverinfo_packet_v3.bin").to_datagram(v).unwrap();
    assert_eq!(again.len(), original.len());
    let name_end = 4 + "Motive".len() + 1;
    let field_end = 4 + 256;
    assert_eq!(again[..name_end], original[..name_end]);
    assert_eq!(again[field_end..], original[field_end..]);
    assert!(again[name_end..field_end].iter().all(|&b| b == 0));
    assert!(original[name_end..field_end].iter().any(|&b| b != 0));
}

#[test]
fn real_frames_re_encode_in_every_supported_version() {
    let m = model_def();
    for name in [
        "mocapframe_packet_v3.bin",
        "mocapframe_packet_occluded_v3.bin",
    ] {
        let f = frame(name);
        for v in [Version::V3_0, Version::V3_1, Version::V4_0, Version::V4_1] {
            let wire = f.to_datagram(v).unwrap();
            assert_eq!(Frame::from_datagram(&wire, v).unwrap(), f, "{name} as {v}");
            // 4.1 adds an i32 byte size to each of the 8 sections, the asset section's
            // count, and the two u32 of the precision timestamp.
            let extra = if v == Version::V4_1 { 8 * 4 + 4 + 8 } else { 0 };
            assert_eq!(wire.len(), packet(name).len() + extra, "{name} as {v}");
        }
    }
    for v in [Version::V3_0, Version::V4_0, Version::V4_1] {
        let wire = m.to_datagram(v).unwrap();
        let back = ModelDef::from_datagram(&wire, v).unwrap();
        if v.major >= 4 {
            // 4.x carries marker names: absent in 3.0, they come back empty.
            let DataSet::RigidBody(rb) = &back.datasets[0] else {
                panic!()
            };
            assert!(rb.markers.iter().all(|k| k.name.as_deref() == Some("")));
        } else {
            assert_eq!(back, m);
        }
    }
    // A frame decoded with the wrong layout fails loudly instead of shifting values.
    let wire = packet("mocapframe_packet_v3.bin");
    assert!(Frame::from_datagram(&wire, Version::V4_1).is_err());
}

#[test]
fn measurement_from_the_real_packets() {
    // RaceQuad's markers 1-3 as the "base", 4-5 as the "tip": any three markers define a
    // frame; the tip must come out finite and its distance to the origin must equal the
    // distance in Motive's frame (a rigid transform preserves distances).
    let f = frame("mocapframe_packet_v3.bin");
    let id = |k| MarkerId::new(2, k);
    let mut cfg = MeasureConfig::markers([id(1), id(2), id(3)], [id(4), id(5), id(1)]);
    cfg.tip = softctl_hw::natnet::PointSource::Markers(vec![id(4), id(5)]);
    let m = Measurer::new(cfg).unwrap().measure(&f);
    let tip = m.tip.unwrap();
    let mm = |k| {
        let p = f.labeled_marker(id(k)).unwrap().position;
        nalgebra::Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])) * 1000.0
    };
    let o = (mm(1) + mm(2) + mm(3)) / 3.0;
    let t = (mm(4) + mm(5)) / 2.0;
    assert!(((t - o).norm() - tip.norm()).abs() < 1e-9);

    // The occluded frame: marker 1 of model 7 is missing, marker 2 occluded.
    let f = frame("mocapframe_packet_occluded_v3.bin");
    let id = |k| MarkerId::new(7, k);
    let base = Measurer::new(MeasureConfig::markers(
        [id(3), id(4), id(5)],
        [id(1), id(2), id(3)],
    ))
    .unwrap();
    assert_eq!(
        base.measure(&f).dropout,
        Some(Dropout::MarkerMissing(id(1)))
    );
    let occl = Measurer::new(MeasureConfig::markers(
        [id(3), id(4), id(5)],
        [id(2), id(3), id(4)],
    ))
    .unwrap();
    assert_eq!(
        occl.measure(&f).dropout,
        Some(Dropout::MarkerOccluded(id(2)))
    );
}

#[test]
fn errors_name_the_message_and_the_offset() {
    let p = packet("serverinfo_packet_v3.bin");
    let mut cut = p[..4 + 267].to_vec();
    cut[2..4].copy_from_slice(&267u16.to_le_bytes());
    let e = Decoder::new(Version::V3_0)
        .unwrap()
        .decode(&cut)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "NAT_SERVERINFO: truncated at payload byte 264: needed 8 bytes, 3 left"
    );
    let e = Decoder::new(Version::V3_0)
        .unwrap()
        .decode(&p[..100])
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "NAT_SERVERINFO: header declares a 279-byte payload, the datagram carries 96"
    );
    let e = Decoder::new(Version::V3_0)
        .unwrap()
        .decode(&p[..3])
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "NatNet header: truncated at payload byte 0: needed 4 bytes, 3 left"
    );
}

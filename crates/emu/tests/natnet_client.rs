//! `NatNetClient` against `TestServer` on loopback (ephemeral ports, bounded waits):
//! unicast with keep-alive, multicast, timeouts, corrupt datagrams, NatNet 4.1, and the
//! tip measurement end to end.

use std::net::{Ipv4Addr, UdpSocket};
use std::time::{Duration, Instant};

use softctl_emu::natnet_server::{MulticastConfig, TestServer, TestServerConfig};
use softctl_hw::natnet::{
    Asset, BaseUsed, ClientConfig, Decoder, EchoRequest, Frame, LabeledMarker, MarkerId,
    MeasureConfig, Measurer, Message, MessageKind, ModelDef, NatNetClient, NatNetError, RigidBody,
    ServerInfo, Transport, Version,
};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/natnet/");

fn packet(name: &str) -> Vec<u8> {
    std::fs::read(format!("{DIR}{name}")).unwrap()
}

fn real_frame() -> Frame {
    Frame::from_datagram(&packet("mocapframe_packet_v3.bin"), Version::V3_0).unwrap()
}

fn real_model() -> ModelDef {
    ModelDef::from_datagram(&packet("modeldef_packet_v3.bin"), Version::V3_0).unwrap()
}

/// The real Motive 2.1 server, as a unicast NatNet 3.0 test server.
fn motive_like() -> TestServerConfig {
    let info = ServerInfo::from_datagram(&packet("serverinfo_packet_v3.bin")).unwrap();
    TestServerConfig {
        server_info: info,
        model_def: real_model(),
        frame_rate: 200.0,
        ..TestServerConfig::default()
    }
}

fn client_for(server: &TestServer) -> ClientConfig {
    ClientConfig {
        command_port: server.command_addr().port(),
        keep_alive: Duration::from_millis(50),
        reply_timeout: Duration::from_millis(500),
        receive_timeout: Duration::from_secs(1),
        ..ClientConfig::default()
    }
}

fn numbered(k: u64) -> Frame {
    Frame {
        frame_number: 1000 + i32::try_from(k).unwrap(),
        ..real_frame()
    }
}

#[test]
fn unicast_handshake_model_def_and_frames() {
    let server = TestServer::start(motive_like(), |k| Some(numbered(k))).unwrap();
    let mut client = NatNetClient::connect(client_for(&server)).unwrap();
    assert_eq!(client.server_info().application_name, "Motive");
    assert_eq!(client.version(), Version::V3_0);
    assert!(!client.server_info().multicast, "the server runs unicast");
    assert_eq!(client.request_model_def().unwrap(), &real_model());
    let mut last = None;
    for _ in 0..20 {
        let f = client.next_frame().unwrap();
        if let Some(prev) = last {
            assert!(f.frame_number > prev, "{} after {prev}", f.frame_number);
        }
        last = Some(f.frame_number);
        assert_eq!(
            Frame {
                frame_number: 0,
                ..f
            },
            Frame {
                frame_number: 0,
                ..real_frame()
            }
        );
    }
    assert_eq!(client.stats().frames, 20);
    assert_eq!(client.stats().decode_errors, 0);
    drop(client);
    let stats = server.stop();
    assert_eq!(stats.connects, 1);
    assert!(stats.model_def_requests >= 1);
    assert!(stats.datagrams_sent >= 20);
}

#[test]
fn keep_alives_keep_a_unicast_stream_and_silence_ends_it() {
    let config = TestServerConfig {
        client_timeout: Duration::from_millis(300),
        ..motive_like()
    };
    let server = TestServer::start(config, |k| Some(numbered(k))).unwrap();

    // Keep-alive every 50 ms: frames for 1 s, well past the 300 ms client timeout.
    let mut alive = NatNetClient::connect(client_for(&server)).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(1) {
        alive.next_frame().unwrap();
    }
    assert!(alive.stats().keep_alives >= 10, "{:?}", alive.stats());

    // No keep-alive for 10 s: the server drops the client after 300 ms, and the client
    // gets a Timeout (never a hang).
    let mut silent = NatNetClient::connect(ClientConfig {
        keep_alive: Duration::from_secs(10),
        receive_timeout: Duration::from_millis(400),
        ..client_for(&server)
    })
    .unwrap();
    let t0 = Instant::now();
    let err = loop {
        match silent.next_frame() {
            Ok(_) => assert!(
                t0.elapsed() < Duration::from_secs(3),
                "frames never stopped"
            ),
            Err(e) => break e,
        }
    };
    assert!(
        matches!(
            err,
            NatNetError::Timeout {
                what: MessageKind::FrameOfData,
                ..
            }
        ),
        "{err}"
    );
    assert!(
        t0.elapsed() >= Duration::from_millis(250),
        "{:?}",
        t0.elapsed()
    );
    assert!(server.stats().keep_alives >= 10);
}

#[test]
fn multicast_stream_on_loopback() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let config = TestServerConfig {
        multicast: Some(MulticastConfig {
            port,
            ..MulticastConfig::default()
        }),
        ..motive_like()
    };
    let server = TestServer::start(config, |k| Some(numbered(k))).unwrap();
    let mut client = NatNetClient::connect(ClientConfig {
        data_port: port,
        transport: Transport::Multicast {
            group: Ipv4Addr::new(239, 255, 42, 99),
            interface: Ipv4Addr::LOCALHOST,
        },
        ..client_for(&server)
    })
    .unwrap();
    assert!(client.server_info().multicast);
    assert_eq!(client.server_info().data_port, port);
    for _ in 0..10 {
        assert!(client.next_frame().unwrap().frame_number >= 1000);
    }
    assert_eq!(
        client.stats().keep_alives,
        0,
        "multicast needs no keep-alive"
    );
}

#[test]
fn no_frames_is_a_timeout_within_the_receive_timeout() {
    let server = TestServer::start(motive_like(), |_| None).unwrap();
    let mut client = NatNetClient::connect(ClientConfig {
        receive_timeout: Duration::from_millis(300),
        ..client_for(&server)
    })
    .unwrap();
    let t0 = Instant::now();
    let err = client.next_frame().unwrap_err();
    let waited = t0.elapsed();
    assert!(matches!(err, NatNetError::Timeout { .. }), "{err}");
    assert!(
        waited >= Duration::from_millis(290) && waited < Duration::from_millis(900),
        "{waited:?}"
    );
    assert!(err.to_string().starts_with("timed out after 3"), "{err}");
    assert!(
        err.to_string().ends_with("ms waiting for NAT_FRAMEOFDATA"),
        "{err}"
    );
}

#[test]
fn no_server_is_a_timeout_not_a_hang() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let t0 = Instant::now();
    let err = NatNetClient::connect(ClientConfig {
        command_port: port,
        reply_timeout: Duration::from_millis(100),
        connect_attempts: 2,
        ..ClientConfig::default()
    })
    .unwrap_err();
    assert!(
        matches!(
            err,
            NatNetError::Timeout {
                what: MessageKind::ServerInfo,
                ..
            }
        ),
        "{err}"
    );
    assert!(t0.elapsed() < Duration::from_secs(2));
}

#[test]
fn corrupt_datagrams_are_skipped_and_counted() {
    let version = Version::V3_0;
    let server = TestServer::start_raw(motive_like(), move |k| {
        let good = numbered(k).to_datagram(version).unwrap();
        let mut flipped = good.clone();
        flipped[12] ^= 0xff; // the other-marker count, 5 → 250: more than the bytes left
        vec![
            vec![7, 0, 255, 255, 1, 2, 3],   // declares 65535 bytes, carries 3
            good[..good.len() / 2].to_vec(), // truncated
            flipped,
            good,
        ]
    })
    .unwrap();
    let mut client = NatNetClient::connect(client_for(&server)).unwrap();
    let mut numbers = Vec::new();
    for _ in 0..10 {
        numbers.push(client.next_frame().unwrap().frame_number);
    }
    assert!(numbers.windows(2).all(|w| w[1] > w[0]), "{numbers:?}");
    let s = client.stats();
    assert!(s.decode_errors >= 20, "{s:?}");
    assert!(
        client
            .last_decode_error()
            .unwrap()
            .starts_with("NAT_FRAMEOFDATA")
    );
}

#[test]
fn natnet_4_1_stream_with_assets_and_precision_time() {
    let mut info = ServerInfo::new("Motive", Version::V4_1);
    info.multicast = false;
    // NatNet 4.x names the markers of a rigid body.
    let mut model = real_model();
    if let softctl_hw::natnet::DataSet::RigidBody(rb) = &mut model.datasets[0] {
        for (k, m) in rb.markers.iter_mut().enumerate() {
            m.name = Some(format!("RaceQuad_{}", k + 1));
        }
    }
    let config = TestServerConfig {
        server_info: info,
        model_def: model.clone(),
        ..TestServerConfig::default()
    };
    let mut frame = real_frame();
    frame.assets.push(Asset {
        id: 9,
        rigid_bodies: vec![RigidBody {
            id: 1,
            params: 1,
            ..RigidBody::default()
        }],
        markers: vec![LabeledMarker {
            id: MarkerId::new(9, 1),
            position: [0.5, 0.25, 0.125],
            ..LabeledMarker::default()
        }],
    });
    frame.timing.precision_timestamp_secs = 1_700_000_000;
    frame.timing.precision_timestamp_fractional_secs = 12345;
    // The 3.0 layout cannot carry either: refused, not silently dropped.
    assert!(frame.to_datagram(Version::V3_0).is_err());
    let sent = frame.clone();
    let server = TestServer::start(config, move |_| Some(sent.clone())).unwrap();
    let mut client = NatNetClient::connect(client_for(&server)).unwrap();
    assert_eq!(client.version(), Version::V4_1);
    assert_eq!(client.request_model_def().unwrap(), &model);
    assert_eq!(client.next_frame().unwrap(), frame);
}

#[test]
fn unsupported_server_version_is_refused_unless_overridden() {
    let fake = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = fake.local_addr().unwrap().port();
    let reply = ServerInfo::new("Future Motive", Version::new(5, 0, 0, 0))
        .to_datagram()
        .unwrap();
    let responder = std::thread::spawn(move || {
        fake.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 1024];
        for _ in 0..2 {
            let (_, src) = fake.recv_from(&mut buf).unwrap();
            fake.send_to(&reply, src).unwrap();
        }
    });
    let config = ClientConfig {
        command_port: port,
        reply_timeout: Duration::from_millis(500),
        ..ClientConfig::default()
    };
    let err = NatNetClient::connect(config.clone()).unwrap_err();
    assert!(
        matches!(err, NatNetError::UnsupportedVersion { major: 5, minor: 0 }),
        "{err}"
    );
    let client = NatNetClient::connect(ClientConfig {
        version_override: Some(Version::V4_1),
        ..config
    })
    .unwrap();
    assert_eq!(client.version(), Version::V4_1);
    drop(client);
    responder.join().unwrap();
}

#[test]
fn command_socket_answers_like_motive() {
    let server = TestServer::start(motive_like(), |k| Some(numbered(k))).unwrap();
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    let decoder = Decoder::new(Version::V3_0).unwrap();
    let mut buf = vec![0u8; 65_536];
    let mut ask = |datagram: &[u8]| -> Message {
        s.send_to(datagram, server.command_addr()).unwrap();
        let n = s.recv(&mut buf).unwrap();
        decoder.decode(&buf[..n]).unwrap()
    };
    // The real discovery packet from NatNetLib: answered with SERVERINFO, no streaming.
    let Message::ServerInfo(info) = ask(&packet("discovery_packet_v3.bin")) else {
        panic!()
    };
    assert_eq!(info.application_name, "Motive");
    let echo = Message::EchoRequest(EchoRequest {
        client_timestamp: 0xdead_beef,
    })
    .to_datagram(Version::V3_0)
    .unwrap();
    let Message::EchoResponse(r) = ask(&echo) else {
        panic!()
    };
    assert_eq!(r.request_timestamp, 0xdead_beef);
    let request = Message::Request("TestRequest".into())
        .to_datagram(Version::V3_0)
        .unwrap();
    assert_eq!(ask(&request), Message::UnrecognizedRequest);
    assert_eq!(
        ask(&packet("requestmodeldef_packet_v3.bin")),
        Message::ModelDef(real_model())
    );
    std::thread::sleep(Duration::from_millis(50));
    let Message::FrameOfData(f) = ask(&[6, 0, 0, 0]) else {
        panic!()
    };
    assert!(f.frame_number >= 1000);
    // Garbage is counted and dropped; the server keeps serving.
    s.send_to(&[0xff; 3], server.command_addr()).unwrap();
    assert!(matches!(
        ask(&packet("connect_packet_v3.bin")),
        Message::ServerInfo(_)
    ));
    let stats = server.stop();
    assert_eq!(stats.bad_requests, 1);
    assert_eq!(stats.echo_requests, 1);
    assert_eq!(stats.connects, 1);
}

#[test]
fn tip_measurement_end_to_end_over_the_network() {
    // Base ring and a tip ring 150 mm above, the rig tilted in Motive's frame; the tip
    // sways by k·0.1 mm in x. Markers go out in a different order every frame.
    let tilt = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.0);
    let offset = nalgebra::Vector3::new(250.0, 1100.0, -400.0);
    let to_motive = move |p: nalgebra::Vector3<f64>| {
        let w = tilt * p + offset;
        [w.x, w.y, w.z].map(|v| (v / 1000.0) as f32)
    };
    let ring = |c: nalgebra::Vector3<f64>| {
        [0.0_f64, 120.0, 240.0].map(|d| {
            let a = d.to_radians();
            c + nalgebra::Vector3::new(35.0 * a.cos(), 35.0 * a.sin(), 0.0)
        })
    };
    let server = TestServer::start(TestServerConfig::default(), move |k| {
        let tip = nalgebra::Vector3::new(0.1 * k as f64, 0.0, 150.0);
        let mut f = Frame {
            frame_number: i32::try_from(k).ok()?,
            ..Frame::default()
        };
        for (model, centre) in [(1, nalgebra::Vector3::zeros()), (2, tip)] {
            for (i, p) in ring(centre).into_iter().enumerate() {
                f.labeled_markers.push(LabeledMarker {
                    id: MarkerId::new(model, u16::try_from(i + 1).ok()?),
                    position: to_motive(p),
                    params: 0x0a,
                    ..LabeledMarker::default()
                });
            }
        }
        let n = f.labeled_markers.len();
        f.labeled_markers.rotate_left(usize::try_from(k).ok()? % n);
        Some(f)
    })
    .unwrap();
    let mut client = NatNetClient::connect(client_for(&server)).unwrap();
    let measurer = Measurer::new(MeasureConfig::default()).unwrap();
    let mut cal = measurer.calibration(10).unwrap();
    while !cal.is_complete() {
        cal.add(&client.next_frame().unwrap());
    }
    let measurer = measurer.with_base(cal.finish().unwrap());
    for _ in 0..20 {
        let f = client.next_frame().unwrap();
        let m = measurer.measure(&f);
        assert_eq!(m.base, BaseUsed::Calibrated);
        let expected = nalgebra::Vector3::new(0.1 * f64::from(f.frame_number), 0.0, 150.0);
        assert!(
            (m.tip.unwrap() - expected).norm() < 2e-3,
            "{:?} vs {expected}",
            m.tip
        );
    }
}

#[test]
fn a_loop_that_fell_behind_catches_up_without_waiting() {
    let mut config = motive_like();
    config.frame_rate = 100.0;
    let server = TestServer::start(config, |k| Some(numbered(k))).unwrap();
    let mut client = NatNetClient::connect(client_for(&server)).unwrap();
    client.request_model_def().unwrap();
    let first = client.next_frame().unwrap().frame_number;
    // a slow controller: 100 ms without reading lets about 10 frames queue up
    std::thread::sleep(Duration::from_millis(100));
    let t = Instant::now();
    let mut newest = first;
    let mut caught_up = 0;
    while let Some(f) = client.try_next_frame().unwrap() {
        assert!(f.frame_number > newest);
        newest = f.frame_number;
        caught_up += 1;
    }
    assert!(t.elapsed() < Duration::from_millis(20), "{:?}", t.elapsed());
    assert!(caught_up >= 5, "only {caught_up} frames were queued");
    // nothing queued: a deadline in the past returns at once, a near one waits for the next
    assert!(client.try_next_frame().unwrap().is_none());
    let t = Instant::now();
    assert!(client.next_frame_until(t).unwrap().is_none());
    let f = client
        .next_frame_until(Instant::now() + Duration::from_millis(200))
        .unwrap()
        .expect("a frame within 200 ms at 100 Hz");
    assert!(f.frame_number > newest);
}

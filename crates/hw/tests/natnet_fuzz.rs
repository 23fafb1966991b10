//! The decoder never panics: random bytes, truncations and byte mutations of every real
//! packet, in every supported version, strict and lenient, give `Ok` or a typed error.
//! Absurd counts are refused before any allocation. Encoding round-trips random frames.

use proptest::prelude::*;
use softctl_hw::natnet::{
    Decoder, Frame, FrameTiming, LabeledMarker, MarkerId, MarkerSet, NatNetError, RigidBody,
    Skeleton, Version,
};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/natnet/");

const VERSIONS: [Version; 4] = [Version::V3_0, Version::V3_1, Version::V4_0, Version::V4_1];

fn packets() -> Vec<Vec<u8>> {
    let mut names: Vec<_> = std::fs::read_dir(DIR)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .collect();
    names.sort();
    assert_eq!(names.len(), 9);
    names.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// Decodes with every decoder; returns how many succeeded. Panics propagate (the test).
fn decode_all(datagram: &[u8]) -> usize {
    let mut ok = 0;
    for v in VERSIONS {
        let d = Decoder::new(v).unwrap();
        for d in [d, d.lenient()] {
            match d.decode(datagram) {
                Ok(_) => ok += 1,
                // Every error renders as one line.
                Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
            }
        }
    }
    ok
}

/// A datagram with header `id` and a correct length around `payload`.
fn with_header(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut d = id.to_le_bytes().to_vec();
    d.extend_from_slice(
        &u16::try_from(payload.len())
            .unwrap_or(u16::MAX)
            .to_le_bytes(),
    );
    d.extend_from_slice(payload);
    d
}

#[test]
fn every_truncation_of_every_packet_is_an_error_and_no_panic() {
    for p in packets() {
        for n in 0..p.len() {
            assert_eq!(decode_all(&p[..n]), 0, "truncated to {n} of {}", p.len());
        }
        assert!(decode_all(&p) > 0);
    }
}

#[test]
fn truncated_payloads_behind_a_fixed_header_are_errors() {
    // The header re-written to match: the cut reaches the field decoders themselves.
    for p in packets() {
        let id = u16::from_le_bytes([p[0], p[1]]);
        for n in 4..p.len() {
            let d = with_header(id, &p[4..n]);
            let _ = decode_all(&d);
            if matches!(id, 1 | 5 | 7) {
                let strict = Decoder::new(Version::V3_0).unwrap().decode(&d);
                assert!(strict.is_err(), "id {id} payload cut to {}", n - 4);
            }
        }
    }
}

#[test]
fn every_single_byte_mutation_of_every_packet_decodes_or_errs() {
    // Exhaustive over positions, a spread of values: 2.1k bytes × 8 values × 8 decoders.
    for p in packets() {
        for i in 0..p.len() {
            for v in [0x00, 0x01, 0x7f, 0x80, 0xfe, 0xff, p[i] ^ 0x01, p[i] ^ 0x80] {
                let mut q = p.clone();
                q[i] = v;
                let _ = decode_all(&q);
            }
        }
    }
}

#[test]
fn absurd_counts_are_refused_without_allocating() {
    // Every 4-byte window of every packet set to 2^31 − 1, −1 and 2^31: counts among them.
    for p in packets() {
        for i in 4..p.len().saturating_sub(3) {
            for word in [i32::MAX, -1, i32::MIN, 0x4000_0000] {
                let mut q = p.clone();
                q[i..i + 4].copy_from_slice(&word.to_le_bytes());
                let _ = decode_all(&q);
            }
        }
    }
    // A frame claiming 2^31 − 1 other markers in 20 bytes: refused by count, naming it.
    let mut payload = Vec::new();
    payload.extend_from_slice(&1i32.to_le_bytes()); // frame number
    payload.extend_from_slice(&0i32.to_le_bytes()); // marker sets
    payload.extend_from_slice(&i32::MAX.to_le_bytes()); // other markers
    payload.extend_from_slice(&[0u8; 12]);
    let e = Decoder::new(Version::V3_0)
        .unwrap()
        .decode(&with_header(7, &payload))
        .unwrap_err();
    assert!(
        matches!(
            e,
            NatNetError::ImplausibleCount {
                count: 2_147_483_647,
                available: 12,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(
        e.to_string(),
        "NAT_FRAMEOFDATA: count 2147483647 cannot fit the 12 bytes left"
    );
    // Peak memory of this whole test binary stays small (Linux: from /proc).
    if let Ok(status) = std::fs::read_to_string("/proc/self/status") {
        let hwm_kb: u64 = status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap_or(0);
        assert!(hwm_kb < 512 * 1024, "peak RSS {hwm_kb} kB");
    }
}

fn arb_packet() -> impl Strategy<Value = Vec<u8>> {
    let p = packets();
    (0..p.len()).prop_map(move |i| p[i].clone())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1500)) {
        decode_all(&bytes);
    }

    #[test]
    fn random_payloads_behind_real_headers_never_panic(
        id in prop::sample::select(vec![0u16, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 13, 14, 100]),
        payload in proptest::collection::vec(any::<u8>(), 0..1500),
    ) {
        decode_all(&with_header(id, &payload));
    }

    #[test]
    fn mutations_of_real_packets_never_panic(
        p in arb_packet(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
        fix_header in any::<bool>(),
    ) {
        let mut q = p;
        for (i, v) in edits {
            let i = i.index(q.len());
            q[i] = v;
        }
        let n = 4 + cut.index(q.len() - 3);
        q.truncate(n);
        if fix_header {
            let len = u16::try_from(q.len() - 4).unwrap();
            q[2..4].copy_from_slice(&len.to_le_bytes());
        }
        decode_all(&q);
    }

    #[test]
    fn random_frames_round_trip_in_3_0_and_4_1(f in arb_frame()) {
        for v in [Version::V3_0, Version::V4_1] {
            let wire = f.to_datagram(v).unwrap();
            prop_assert_eq!(&Frame::from_datagram(&wire, v).unwrap(), &f);
            let decoded = Decoder::new(v).unwrap().decode(&wire).unwrap();
            prop_assert_eq!(decoded.to_datagram(v).unwrap(), wire);
        }
    }
}

fn arb_f32() -> impl Strategy<Value = f32> {
    // Finite values: NaN ≠ NaN would defeat the equality check, not the codec.
    -10.0f32..10.0
}

fn arb_rigid_body() -> impl Strategy<Value = RigidBody> {
    (
        any::<i32>(),
        [arb_f32(), arb_f32(), arb_f32()],
        [arb_f32(), arb_f32(), arb_f32(), arb_f32()],
        arb_f32(),
        any::<u16>(),
    )
        .prop_map(
            |(id, position, orientation, mean_error, params)| RigidBody {
                id,
                position,
                orientation,
                mean_error,
                params,
            },
        )
}

fn arb_frame() -> impl Strategy<Value = Frame> {
    let marker = (
        any::<i16>(),
        any::<u16>(),
        [arb_f32(), arb_f32(), arb_f32()],
        any::<u16>(),
    )
        .prop_map(|(model, marker, position, params)| LabeledMarker {
            id: MarkerId::new(model, marker),
            position,
            size: 0.014,
            params,
            residual: 0.0001,
        });
    let set = (
        "[a-zA-Z0-9_]{0,12}",
        proptest::collection::vec([arb_f32(), arb_f32(), arb_f32()], 0..4),
    )
        .prop_map(|(name, markers)| MarkerSet { name, markers });
    let skeleton = (
        any::<i32>(),
        proptest::collection::vec(arb_rigid_body(), 0..3),
    )
        .prop_map(|(id, bones)| Skeleton { id, bones });
    (
        any::<i32>(),
        proptest::collection::vec(set, 0..3),
        proptest::collection::vec([arb_f32(), arb_f32(), arb_f32()], 0..4),
        proptest::collection::vec(arb_rigid_body(), 0..4),
        proptest::collection::vec(skeleton, 0..2),
        proptest::collection::vec(marker, 0..8),
        (
            any::<u32>(),
            any::<u32>(),
            0.0f64..1e6,
            any::<u64>(),
            any::<u64>(),
            any::<u64>(),
        ),
        any::<u16>(),
    )
        .prop_map(
            |(frame_number, marker_sets, other, rigid, skeletons, labeled, t, params)| Frame {
                frame_number,
                marker_sets,
                other_markers: other,
                rigid_bodies: rigid,
                skeletons,
                labeled_markers: labeled,
                timing: FrameTiming {
                    timecode: t.0,
                    timecode_subframe: t.1,
                    timestamp: t.2,
                    camera_mid_exposure: t.3,
                    camera_data_received: t.4,
                    transmit: t.5,
                    ..FrameTiming::default()
                },
                params,
                ..Frame::default()
            },
        )
}

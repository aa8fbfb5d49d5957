use super::*;
use proptest::prelude::*;

fn buf(len: usize) -> AlignedBuf {
    let mut b = AlignedBuf::with_capacity(len);
    b.set_len(len);
    b
}

#[test]
fn header_layout_is_the_documented_one() {
    let mut s = Stamper::new(0xdead_beef);
    let mut b = buf(tactile_len(3));
    let n = s
        .tactile(b.spare(), 0x0102_0304_0506_0708, &[1, 2, 0xffff])
        .unwrap();
    b.set_len(n);
    let bytes = b.as_bytes();
    assert_eq!(&bytes[0..4], b"PSTK");
    assert_eq!(&bytes[4..6], &1u16.to_le_bytes());
    assert_eq!(&bytes[6..8], &3u16.to_le_bytes());
    assert_eq!(&bytes[8..12], &0xdead_beefu32.to_le_bytes());
    assert_eq!(&bytes[12..16], &((n - 32) as u32).to_le_bytes());
    assert_eq!(&bytes[16..24], &1u64.to_le_bytes());
    assert_eq!(&bytes[24..32], &0x0102_0304_0506_0708u64.to_le_bytes());
    assert_eq!(&bytes[32..36], &3u32.to_le_bytes());
    assert_eq!(&bytes[40..46], &[1, 0, 2, 0, 0xff, 0xff]);
    assert_eq!(n, 46);
}

#[test]
fn every_type_round_trips() {
    let mut s = Stamper::new(7);
    let mut b = buf(4096);
    let q = [0.1, -0.2, 0.3];
    let qd = [1.0, 2.0, -3.5];
    let n = s.joint_state(b.spare(), 11, &q, &qd).unwrap();
    b.set_len(n);
    let (h, m) = decode(b.as_bytes(), MsgType::JointState).unwrap();
    assert_eq!((h.sequence, h.stamp_ns, h.publisher), (1, 11, 7));
    assert_eq!(m, Message::JointState { q: &q, qdot: &qd });

    let n = s
        .joint_command(b.spare(), 12, &qd, COMMAND_FLAG_STOPPING)
        .unwrap();
    b.set_len(n);
    let (h, m) = decode(b.as_bytes(), MsgType::JointCommand).unwrap();
    assert_eq!(h.sequence, 2);
    assert_eq!(
        m,
        Message::JointCommand {
            qdot: &qd,
            flags: 1
        }
    );

    let d = [100u16, 200, 300, 400, 500, 600];
    let st = [5u8, 5, 255, 5, 0, 5];
    let n = s.tof(b.spare(), 13, 2, 3, &d, &st).unwrap();
    b.set_len(n);
    let (_, m) = decode(b.as_bytes(), MsgType::Tof).unwrap();
    assert_eq!(
        m,
        Message::Tof {
            sensors: 2,
            zones: 3,
            distance_mm: &d,
            status: &st
        }
    );

    let n = s.bytes(b.spare(), 14, b"hello").unwrap();
    b.set_len(n);
    let (h, m) = decode(b.as_bytes(), MsgType::Bytes).unwrap();
    assert_eq!(h.sequence, 4);
    assert_eq!(m, Message::Bytes(b"hello"));
}

#[test]
fn decode_refuses_every_kind_of_bad_message() {
    let mut s = Stamper::new(1);
    let mut b = buf(256);
    let n = s.tactile(b.spare(), 1, &[1, 2, 3, 4]).unwrap();
    b.set_len(n);
    let good = b.as_bytes().to_vec();

    assert!(matches!(
        decode(b.as_bytes(), MsgType::Tof),
        Err(DecodeError::WrongType {
            expected: MsgType::Tof,
            found: MsgType::Tactile
        })
    ));
    assert!(matches!(
        decode(&b.as_bytes()[..20], MsgType::Tactile),
        Err(DecodeError::TooShort { len: 20, .. })
    ));
    let tampered = |at: usize, val: u8| {
        let mut m = good.clone();
        m[at] = val;
        let mut a = AlignedBuf::with_capacity(m.len());
        a.set(&m);
        decode(a.as_bytes(), MsgType::Tactile).map(|_| ())
    };
    assert_eq!(
        tampered(0, b'X'),
        Err(DecodeError::BadMagic { found: *b"XSTK" })
    );
    assert_eq!(tampered(4, 2), Err(DecodeError::SchemaVersion { found: 2 }));
    assert_eq!(tampered(6, 99), Err(DecodeError::UnknownType { found: 99 }));
    assert!(matches!(tampered(12, 3), Err(DecodeError::Length { .. })));
    assert!(matches!(tampered(32, 5), Err(DecodeError::Length { .. })));

    // The same bytes one byte off an 8-byte boundary.
    let mut a = AlignedBuf::with_capacity(good.len() + 8);
    a.spare()[1..1 + good.len()].copy_from_slice(&good);
    a.set_len(good.len() + 1);
    assert!(matches!(
        decode(&a.as_bytes()[1..], MsgType::Tactile),
        Err(DecodeError::Misaligned { .. })
    ));
    // Messages render for people.
    let e = decode(b.as_bytes(), MsgType::Tof).unwrap_err().to_string();
    assert_eq!(e, "message type tactile on a topic that carries tof");
}

#[test]
fn encode_refuses_small_buffers_and_bad_shapes() {
    let mut s = Stamper::new(1);
    let mut small = [0u8; 40];
    assert_eq!(
        s.tactile(&mut small, 0, &[1]),
        Err(EncodeError::BufferTooSmall { need: 42, have: 40 })
    );
    let mut b = buf(256);
    assert!(matches!(
        s.joint_state(b.spare(), 0, &[1.0], &[1.0, 2.0]),
        Err(EncodeError::Shape(_))
    ));
    assert!(matches!(
        s.tof(b.spare(), 0, 2, 2, &[1, 2, 3], &[0; 4]),
        Err(EncodeError::Shape(_))
    ));
    // Refused writes do not consume a sequence number.
    assert_eq!(s.next_sequence(), 1);
}

#[test]
fn aligned_buf_is_aligned_and_bounded() {
    let mut a = AlignedBuf::with_capacity(13);
    assert_eq!(a.capacity(), 16);
    assert_eq!(a.as_bytes().as_ptr() as usize % ALIGN, 0);
    assert!(a.set(&[1; 16]));
    assert!(!a.set(&[2; 17]));
    assert_eq!(a.as_bytes(), &[1; 16]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Random bytes, and valid messages with one byte changed, never panic the
    /// decoder; whatever decodes has lengths consistent with its byte count.
    #[test]
    fn decoder_never_panics(data in proptest::collection::vec(any::<u8>(), 0..200),
                            taxels in 0usize..40, flip in 0usize..200, val in any::<u8>()) {
        let mut a = AlignedBuf::with_capacity(256);
        a.set(&data);
        for t in [MsgType::JointState, MsgType::JointCommand, MsgType::Tactile, MsgType::Tof, MsgType::Bytes] {
            let _ = decode(a.as_bytes(), t);
        }
        let mut s = Stamper::new(3);
        let raw: Vec<u16> = (0..taxels as u16).collect();
        let n = s.tactile(a.spare(), 5, &raw).unwrap();
        a.set_len(n);
        let mut m = a.as_bytes().to_vec();
        let i = flip % m.len();
        m[i] = val;
        a.set(&m);
        if let Ok((_, Message::Tactile { raw })) = decode(a.as_bytes(), MsgType::Tactile) {
            prop_assert_eq!(tactile_len(raw.len()), m.len());
        }
    }
}

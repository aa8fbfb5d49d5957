//! Bad payloads at the input port (issue 6, item 10 and the transport side of
//! item 9), over the engine's in-process topic: wrong type, wrong schema
//! version, garbage and re-delivered messages are refused with a clear error
//! and counted, and never become a sample.

use priostack_wire::port::{InputPort, Publisher, local};
use priostack_wire::{self as wire, AlignedBuf, DecodeError, MsgType, SCHEMA_VERSION, Stamper};

fn tactile(s: &mut Stamper, stamp_ns: u64, raw: &[u16]) -> Vec<u8> {
    let mut b = AlignedBuf::with_capacity(wire::tactile_len(raw.len()));
    let n = s.tactile(b.spare(), stamp_ns, raw).unwrap();
    b.set_len(n);
    b.as_bytes().to_vec()
}

#[test]
fn a_payload_of_the_wrong_type_is_refused_with_a_clear_error() {
    let (mut p, sub) = local::topic("panda/skin", 256, 8);
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut s = Stamper::new(1);
    let mut b = AlignedBuf::with_capacity(wire::bytes_len(4));
    let n = s.bytes(b.spare(), 10, &[1, 2, 3, 4]).unwrap();
    b.set_len(n);
    p.publish(b.as_bytes()).unwrap();
    port.poll();
    assert!(port.sample().is_none(), "never forwarded");
    let err = port.last_error().expect("refused");
    assert_eq!(
        *err,
        DecodeError::WrongType {
            expected: MsgType::Tactile,
            found: MsgType::Bytes
        }
    );
    assert_eq!(
        err.to_string(),
        "message type bytes on a topic that carries tactile"
    );
    assert_eq!(port.stats().undecodable, 1);
    // The next valid message is taken.
    p.publish(&tactile(&mut s, 20, &[5, 6])).unwrap();
    port.poll();
    assert!(port.sample().is_some());
}

#[test]
fn a_payload_of_another_schema_version_is_refused_with_a_clear_error() {
    let (mut p, sub) = local::topic("panda/skin", 256, 8);
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut s = Stamper::new(1);
    let mut msg = tactile(&mut s, 10, &[1, 2]);
    let future = SCHEMA_VERSION + 1;
    msg[4..6].copy_from_slice(&future.to_le_bytes()); // schema_version follows the magic
    p.publish(&msg).unwrap();
    port.poll();
    assert!(port.sample().is_none());
    let err = port.last_error().expect("refused");
    assert_eq!(*err, DecodeError::SchemaVersion { found: future });
    assert!(
        err.to_string().contains(&format!(
            "schema version {future}, this build reads version {SCHEMA_VERSION}"
        )),
        "{err}"
    );
    // Garbage (not a priostack message at all).
    let mut junk = vec![0u8; 48];
    junk[..4].copy_from_slice(b"HTTP");
    p.publish(&junk).unwrap();
    port.poll();
    assert!(matches!(
        port.last_error(),
        Some(DecodeError::BadMagic { .. })
    ));
    assert!(port.sample().is_none());
    assert_eq!(port.stats().undecodable, 2);
}

#[test]
fn a_redelivered_message_is_discarded_and_counted() {
    let (mut p, sub) = local::topic("panda/skin", 256, 8);
    let mut port = InputPort::new(Box::new(sub), MsgType::Tactile, 0);
    let mut s = Stamper::new(1);
    let msg = tactile(&mut s, 10, &[1, 2]);
    p.publish(&msg).unwrap();
    port.poll();
    let first = port.sample().unwrap().sequence;
    p.publish(&msg).unwrap(); // the transport delivers it again
    port.poll();
    assert_eq!(port.stats().duplicates, 1);
    assert_eq!(port.sample().unwrap().sequence, first, "not a new sample");
    port.poll(); // nothing new: not a duplicate
    assert_eq!(port.stats().duplicates, 1);
}

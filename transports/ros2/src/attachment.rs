//! The attachment rmw_zenoh puts on every sample and requires on every
//! sample it receives (one without is dropped): the publisher's sequence
//! number, the source timestamp and the publisher's GID, serialised with
//! zenoh-ext's serializer (integers little-endian, arrays prefixed by their
//! LEB128 length).
//!
//! Two layouts exist. rmw_zenoh 0.2.4 and later (Jazzy from April 2025,
//! every Kilted and Rolling release) write 33 bytes: `int64 sequence`,
//! `int64 timestamp`, `0x10`, 16 GID bytes. Jazzy 0.2.0–0.2.3 prefixed each
//! field with its name as a zenoh-ext string (77 bytes). A reader of one
//! layout rejects the other, so a publisher picks one
//! ([`AttachmentFormat`]); the subscriber reads both.

/// Bytes of a GID.
pub const GID_LEN: usize = 16;

/// Which layout priostack writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AttachmentFormat {
    /// rmw_zenoh ≥ 0.2.4 (Jazzy updates, Kilted, Rolling): 33 bytes.
    #[default]
    Current,
    /// rmw_zenoh 0.2.0–0.2.3 (early Jazzy): field names before each value.
    Jazzy023,
}

/// One sample's attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// Per publisher, from 1.
    pub sequence: i64,
    /// Publication time, ns since the UNIX epoch.
    pub source_timestamp: i64,
    /// The publisher's GID.
    pub gid: [u8; GID_LEN],
}

/// Why an attachment was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AttachmentError {
    /// None at all (rmw_zenoh drops such samples too).
    #[error("the sample has no rmw_zenoh attachment")]
    Missing,
    /// Neither layout.
    #[error("the attachment ({0} bytes) is neither rmw_zenoh layout")]
    Malformed(usize),
}

const KEYS: [&[u8]; 3] = [b"sequence_number", b"source_timestamp", b"source_gid"];

impl Attachment {
    /// Append the serialised attachment to `out` (cleared first).
    pub fn write(&self, format: AttachmentFormat, out: &mut Vec<u8>) {
        out.clear();
        let key = |out: &mut Vec<u8>, k: &[u8]| {
            // LEB128 of lengths below 128 is the length byte itself.
            out.push(k.len() as u8);
            out.extend_from_slice(k);
        };
        let legacy = format == AttachmentFormat::Jazzy023;
        if legacy {
            key(out, KEYS[0]);
        }
        out.extend_from_slice(&self.sequence.to_le_bytes());
        if legacy {
            key(out, KEYS[1]);
        }
        out.extend_from_slice(&self.source_timestamp.to_le_bytes());
        if legacy {
            key(out, KEYS[2]);
        }
        out.push(GID_LEN as u8);
        out.extend_from_slice(&self.gid);
    }

    /// Read either layout.
    pub fn read(bytes: &[u8]) -> Result<Attachment, AttachmentError> {
        let bad = AttachmentError::Malformed(bytes.len());
        let mut at = 0;
        let mut field = |key: Option<&[u8]>, n: usize| -> Result<&[u8], AttachmentError> {
            if let Some(k) = key {
                let end = at + 1 + k.len();
                if bytes.get(at) != Some(&(k.len() as u8)) || bytes.get(at + 1..end) != Some(k) {
                    return Err(bad);
                }
                at = end;
            }
            let v = bytes.get(at..at + n).ok_or(bad)?;
            at += n;
            Ok(v)
        };
        let legacy = bytes.len() == 77;
        let k = |i: usize| legacy.then_some(KEYS[i]);
        let seq = i64::from_le_bytes(field(k(0), 8)?.try_into().map_err(|_| bad)?);
        let ts = i64::from_le_bytes(field(k(1), 8)?.try_into().map_err(|_| bad)?);
        let gid = field(k(2), 1 + GID_LEN)?;
        if gid[0] != GID_LEN as u8 || at != bytes.len() {
            return Err(bad);
        }
        Ok(Attachment {
            sequence: seq,
            source_timestamp: ts,
            gid: gid[1..].try_into().map_err(|_| bad)?,
        })
    }
}

/// A priostack publisher run id from a GID (never 0, "unknown"): its
/// first four bytes, as rmw_zenoh's GIDs are hashes (XXH3-128 of the
/// publisher's liveliness token, which holds its session id).
pub fn run_id(gid: &[u8; GID_LEN]) -> u32 {
    u32::from_le_bytes([gid[0], gid[1], gid[2], gid[3]]).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Attachment {
        Attachment {
            sequence: 1,
            source_timestamp: 1_700_000_000_123_456_789,
            gid: std::array::from_fn(|i| 0x10 + i as u8),
        }
    }

    #[test]
    fn current_layout_is_the_33_bytes_zenoh_ext_writes() {
        // zenoh.ext.z_serialize((Int64(1), Int64(1700000000123456789),
        // [UInt8(0x10 + i) for i in range(16)])) with PyPI eclipse-zenoh 1.10.2.
        let expect = "0100000000000000\
                      15cd853dfe9c9717\
                      10\
                      101112131415161718191a1b1c1d1e1f";
        let mut out = Vec::new();
        sample().write(AttachmentFormat::Current, &mut out);
        let hex: String = out.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, expect);
        assert_eq!(Attachment::read(&out).unwrap(), sample());
    }

    #[test]
    fn legacy_layout_round_trips_and_is_77_bytes() {
        let mut out = Vec::new();
        sample().write(AttachmentFormat::Jazzy023, &mut out);
        assert_eq!(out.len(), 77);
        assert_eq!(&out[..16], b"\x0fsequence_number");
        assert_eq!(Attachment::read(&out).unwrap(), sample());
    }

    #[test]
    fn malformed_attachments_are_refused() {
        let mut out = Vec::new();
        sample().write(AttachmentFormat::Current, &mut out);
        for cut in 0..out.len() {
            assert!(Attachment::read(&out[..cut]).is_err(), "cut {cut}");
        }
        out.push(0);
        assert!(Attachment::read(&out).is_err());
        let mut wrong = Vec::new();
        sample().write(AttachmentFormat::Jazzy023, &mut wrong);
        wrong[1] = b'S';
        assert!(Attachment::read(&wrong).is_err());
    }

    #[test]
    fn run_ids_are_never_zero() {
        assert_eq!(run_id(&[0; 16]), 1);
        assert_ne!(
            run_id(&sample().gid),
            run_id(&std::array::from_fn(|i| (7 * i) as u8))
        );
        assert_ne!(run_id(&sample().gid), 1);
    }
}

//! Any bytes through the payload decoder, as every expected type, aligned the
//! way transports deliver them: an error or a message, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use priostack_engine::wire::{self, AlignedBuf, MsgType};

fuzz_target!(|data: &[u8]| {
    let mut buf = AlignedBuf::with_capacity(data.len());
    if !buf.set(data) {
        return;
    }
    let _ = wire::header(buf.as_bytes());
    for t in [
        MsgType::JointState,
        MsgType::JointCommand,
        MsgType::Tactile,
        MsgType::Tof,
        MsgType::Bytes,
    ] {
        let _ = wire::decode(buf.as_bytes(), t);
    }
});

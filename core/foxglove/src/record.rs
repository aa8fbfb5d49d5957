//! The view's channels into a recording: a sink of the SDK's context that
//! hands every channel and message to a [`RecordOut`] (the program's MCAP
//! writer, `core/record`), so one file holds priostack's channels and the
//! view's.

use foxglove::{ChannelId, FoxgloveError, Metadata, RawChannel, Sink, SinkId};
use std::sync::Arc;

/// Where recorded view messages go.
pub trait RecordOut: Send + Sync {
    /// A new channel: topic, message encoding, and the schema (name,
    /// encoding, data).
    fn channel(&self, topic: &str, message_encoding: &str, schema: (&str, &str, &[u8]));
    /// One message on a channel announced before (log time in ns).
    fn message(&self, topic: &str, log_time: u64, data: &[u8]);
}

/// A sink that records every channel of its context.
pub struct RecordSink {
    id: SinkId,
    out: Box<dyn RecordOut>,
}

impl RecordSink {
    /// A sink writing to `out`.
    pub fn new(out: Box<dyn RecordOut>) -> Arc<RecordSink> {
        Arc::new(RecordSink {
            id: SinkId::next(),
            out,
        })
    }
}

impl Sink for RecordSink {
    fn id(&self) -> SinkId {
        self.id
    }

    fn log(
        &self,
        channel: &RawChannel,
        msg: &[u8],
        metadata: &Metadata,
    ) -> Result<(), FoxgloveError> {
        self.out.message(channel.topic(), metadata.log_time, msg);
        Ok(())
    }

    fn add_channels(&self, channels: &[&Arc<RawChannel>]) -> Option<Vec<ChannelId>> {
        for c in channels {
            let (name, encoding, data): (&str, &str, &[u8]) = match c.schema() {
                Some(s) => (&s.name, &s.encoding, &s.data),
                None => ("", "", &[]),
            };
            self.out
                .channel(c.topic(), c.message_encoding(), (name, encoding, data));
        }
        None
    }
}

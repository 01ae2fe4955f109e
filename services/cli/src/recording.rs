//! MCAP recordings of the bus: every message as it travelled (protobuf), on a channel per key, with the
//! contract's own descriptors as each channel's schema, so Foxglove, rosbag2's MCAP plugin and the
//! `mcap` readers decode them without this project; beside them the Foxglove scene drawn from them
//! ([`crate::scene`]), in Foxglove's own schemas. Pure: the `bvip record` and `bvip up --record`
//! shells feed it what they receive.
//!
//! Times, all on wall clocks (ns since the Unix epoch, UTC), so that a robot's and a laptop's messages
//! share one axis when their clocks are synchronised: a message's log time is its header's
//! `utc_stamp_ns` (its stamp mapped through the publishing host's clocks; the monotonic `stamp_ns`
//! where that is missing), its publish time when the recorder received it; a scene message has the
//! times of the message it was drawn from. Chunks are zstd-compressed and closed at least every
//! [`CHUNK_EVERY_NS`], so a recorder that dies leaves a file readable up to its last closed chunk.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use bvip_msgs::Header;
use prost::Message;

use crate::scene::SceneMessage;

/// A chunk is closed (and written through) at least this often, ns: what a crash may lose.
pub const CHUNK_EVERY_NS: u64 = 1_000_000_000;

/// The uncompressed size at which a chunk is closed sooner, bytes.
const CHUNK_SIZE: u64 = 1 << 20;

/// A recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create the recording {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Writing the file failed.
    #[error("cannot write the recording {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The MCAP writer's error.
        #[source]
        source: mcap::McapError,
    },
}

/// Only the header of a top-level contract message (its field 1): decoding it skips the rest.
#[derive(Clone, PartialEq, prost::Message)]
struct HeaderOnly {
    #[prost(message, optional, tag = "1")]
    header: Option<Header>,
}

/// When a contract message happened, by its own header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogStamp {
    /// The header's `utc_stamp_ns` (its monotonic `stamp_ns` where that is missing; the reception
    /// time where the header is), ns.
    pub log_time_ns: u64,
    /// The header's sequence number (truncated), 0 without one.
    pub sequence: u32,
    /// False when the payload had no decodable header.
    pub from_header: bool,
}

impl LogStamp {
    /// The stamp of `payload`, a top-level contract message received at `received_ns`.
    pub fn of(payload: &[u8], received_ns: u64) -> Self {
        let header = HeaderOnly::decode(payload).ok().and_then(|h| h.header);
        match header {
            Some(h) if h.utc_stamp_ns != 0 || h.stamp_ns != 0 => Self {
                log_time_ns: if h.utc_stamp_ns != 0 {
                    h.utc_stamp_ns
                } else {
                    h.stamp_ns
                },
                sequence: h.seq as u32,
                from_header: true,
            },
            _ => Self {
                log_time_ns: received_ns,
                sequence: 0,
                from_header: false,
            },
        }
    }
}

/// Counts of a recording.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Messages written.
    pub messages: u64,
    /// Channels (keys) written.
    pub channels: usize,
    /// Messages whose payload had no decodable header (recorded with their publish time as log time).
    pub headerless: u64,
}

/// An MCAP file being written.
pub struct McapRecorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// Schema id per message type, channel id and next sequence per key.
    schemas: HashMap<String, u16>,
    channels: HashMap<String, u16>,
    last_chunk_ns: u64,
    stats: RecordStats,
}

impl McapRecorder {
    /// A recording at `path` (replaced if it exists), its metadata naming `robot_id`.
    pub fn create(path: &Path, robot_id: &str) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_owned(),
            source,
        })?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            .profile("")
            .library(concat!("bvip ", env!("CARGO_PKG_VERSION")));
        let write_err = |source| RecordError::Write {
            path: path.to_owned(),
            source,
        };
        let mut writer = options.create(BufWriter::new(file)).map_err(write_err)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "bvip".into(),
                metadata: BTreeMap::from([
                    ("robot_id".to_owned(), robot_id.to_owned()),
                    (
                        "log_time".to_owned(),
                        "the message header's utc_stamp_ns: its stamp on the publishing host's \
                         wall clock, ns since the Unix epoch (the monotonic stamp_ns if missing)"
                            .to_owned(),
                    ),
                    (
                        "publish_time".to_owned(),
                        "reception by the recorder: ns since the Unix epoch on its wall clock"
                            .to_owned(),
                    ),
                ]),
            })
            .map_err(write_err)?;
        Ok(Self {
            path: path.to_owned(),
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            last_chunk_ns: 0,
            stats: RecordStats::default(),
        })
    }

    fn err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// The channel of `key`, registered on first use with the schema `schema_name` (`encoding`
    /// protobuf, described by the `FileDescriptorSet` `schema_data`).
    fn channel(
        &mut self,
        key: &str,
        schema_name: &str,
        schema_data: &[u8],
    ) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(key) {
            return Ok(id);
        }
        let schema = match self.schemas.get(schema_name) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer
                    .add_schema(schema_name, "protobuf", schema_data)
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(schema_name.to_owned(), id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema, key, "protobuf", &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.channels.insert(key.to_owned(), id);
        self.stats.channels = self.channels.len();
        Ok(id)
    }

    fn write_message(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        received_ns: u64,
        payload: &[u8],
    ) -> Result<(), RecordError> {
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time: received_ns,
                },
                payload,
            )
            .map_err(|e| self.err(e))?;
        self.stats.messages += 1;
        if received_ns.saturating_sub(self.last_chunk_ns) >= CHUNK_EVERY_NS {
            self.writer.flush().map_err(|e| self.err(e))?;
            self.last_chunk_ns = received_ns;
        }
        Ok(())
    }

    /// Writes `payload`, a contract `message_type` (full protobuf name) received on `key` at
    /// `received_ns` and stamped `stamp` (its [`LogStamp::of`]).
    pub fn write(
        &mut self,
        key: &str,
        message_type: &str,
        payload: &[u8],
        stamp: LogStamp,
        received_ns: u64,
    ) -> Result<(), RecordError> {
        let channel = self.channel(key, message_type, bvip_msgs::SCHEMA_DESCRIPTOR_SET)?;
        if !stamp.from_header {
            self.stats.headerless += 1;
        }
        self.write_message(
            channel,
            stamp.sequence,
            stamp.log_time_ns,
            received_ns,
            payload,
        )?;
        Ok(())
    }

    /// Writes a scene message on `key` (its topic under the robot prefix) with the log time of the
    /// contract message it was drawn from.
    pub fn write_scene(
        &mut self,
        key: &str,
        message: &SceneMessage,
        log_time: u64,
        received_ns: u64,
    ) -> Result<(), RecordError> {
        let schema = message.topic.schema.schema();
        let channel = self.channel(key, &schema.name, &schema.data)?;
        self.write_message(channel, 0, log_time, received_ns, &message.data)
    }

    /// What has been written so far.
    pub fn stats(&self) -> &RecordStats {
        &self.stats
    }

    /// Closes the file: the last chunk, the index and the summary.
    pub fn finish(mut self) -> Result<RecordStats, RecordError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        Ok(self.stats)
    }
}

//! Streaming reader: every message in file order, with its topic and log time, from complete or
//! truncated recordings.
//!
//! The file is read front to back with the `mcap` crate's sans-IO linear reader, which needs no
//! summary section, so a file cut short by a crash reads up to its last complete chunk. Each
//! chunk's CRC is checked before any of its messages is handed out (`prevalidate_chunk_crcs`),
//! so a torn or corrupted chunk yields nothing rather than garbage; the reader then stops with
//! [`RecordingError::Damaged`], after the callback has seen everything before the damage.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{RecordingError, Result};
use crate::msg::{AnyMessage, RosMessage, Topic};
use crate::writer::{METADATA_NAME, RecordingInfo};

/// Largest record accepted (a chunk is about one second of data, a few MB).
const RECORD_LENGTH_LIMIT: usize = 512 * 1024 * 1024;
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A channel as declared in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic_name: String,
    /// The topic, when it is one of the recording's.
    pub topic: Option<Topic>,
    pub message_encoding: String,
    pub schema_id: u16,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
    pub metadata: BTreeMap<String, String>,
}

impl ChannelInfo {
    /// `Ok(topic)` when the channel is one of ours with the expected schema and encoding;
    /// `Ok(None)` for a topic this crate does not know; an error when a known topic carries an
    /// unexpected schema or encoding.
    pub fn checked_topic(&self, path: &Path) -> Result<Option<Topic>> {
        let Some(topic) = self.topic else {
            return Ok(None);
        };
        if self.schema_name != topic.type_name() || self.schema_encoding != "ros2msg" {
            return Err(RecordingError::UnknownSchema {
                path: path.to_path_buf(),
                topic: self.topic_name.clone(),
                schema: self.schema_name.clone(),
                encoding: self.schema_encoding.clone(),
                expected: topic.type_name(),
            });
        }
        if self.message_encoding != "cdr" {
            return Err(RecordingError::UnsupportedEncoding {
                path: path.to_path_buf(),
                topic: self.topic_name.clone(),
                encoding: self.message_encoding.clone(),
            });
        }
        Ok(Some(topic))
    }
}

/// One message, borrowed from the reader's buffers for the duration of a callback.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    pub channel: &'a ChannelInfo,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    /// CDR bytes (encapsulation header included).
    pub data: &'a [u8],
}

/// How a complete read ended.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadEnd {
    pub messages: u64,
    /// The file had its footer and end magic (it was finished, not cut short).
    pub complete: bool,
    /// The Statistics record of the summary, when the file has one.
    pub statistics: Option<mcap::records::Statistics>,
}

/// A value read from a file together with the damage that stopped the read, if any.
#[derive(Debug)]
pub struct Partial<T> {
    /// Everything that could be read.
    pub value: T,
    /// Why reading stopped early ([`RecordingError::Damaged`] and friends), `None` when the
    /// whole file was read.
    pub damage: Option<RecordingError>,
}

impl<T> Partial<T> {
    /// The value, or the damage as an error.
    pub fn into_result(self) -> Result<T> {
        match self.damage {
            None => Ok(self.value),
            Some(e) => Err(e),
        }
    }
}

/// Reads one recording front to back.
pub struct RecordingReader {
    path: PathBuf,
    file: File,
    file_len: u64,
    bytes_fed: u64,
    reader: LinearReader,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, ChannelInfo>,
    metadata: Vec<mcap::records::Metadata>,
}

impl RecordingReader {
    /// Open `path` and check the MCAP magic.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let mut file = File::open(&path).map_err(|e| RecordingError::io(&path, e))?;
        let file_len = file
            .metadata()
            .map_err(|e| RecordingError::io(&path, e))?
            .len();
        let mut start = [0u8; 8];
        let n = read_up_to(&mut file, &mut start).map_err(|e| RecordingError::io(&path, e))?;
        if n < MAGIC.len() || start != *MAGIC {
            return Err(RecordingError::NotMcap {
                path,
                start: start.get(..n).unwrap_or_default().to_vec(),
            });
        }
        let options = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT);
        Ok(Self {
            path,
            file,
            file_len,
            bytes_fed: MAGIC.len() as u64,
            reader: LinearReader::new_with_options(options),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            metadata: Vec::new(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Channels declared so far (all of them once a read has finished).
    pub fn channels(&self) -> impl Iterator<Item = &ChannelInfo> {
        self.channels.values()
    }

    /// Metadata records seen so far.
    pub fn metadata(&self) -> &[mcap::records::Metadata] {
        &self.metadata
    }

    /// The `clf_rig` file metadata, if it has been read (it is the first record of a recording).
    pub fn info(&self) -> Option<RecordingInfo> {
        self.metadata
            .iter()
            .find(|m| m.name == METADATA_NAME)
            .map(|m| RecordingInfo::from_map(&m.metadata))
    }

    /// Call `f` with every message in file order. Stops at the first error: an error from `f`
    /// is returned as is; damage in the file is [`RecordingError::Damaged`], returned after `f`
    /// has seen every message before it. Schema, channel and metadata records are collected
    /// on the way and are available from the reader afterwards. A reader reads its file once:
    /// open a new one to read again.
    pub fn for_each_message(
        &mut self,
        mut f: impl FnMut(MessageRef<'_>) -> Result<()>,
    ) -> Result<ReadEnd> {
        let mut end = ReadEnd::default();
        loop {
            let event = match self.reader.next_event() {
                None => break,
                Some(Ok(event)) => event,
                Some(Err(source)) => {
                    return Err(RecordingError::Damaged {
                        path: self.path.clone(),
                        offset: self.bytes_fed,
                        file_len: self.file_len,
                        messages_read: end.messages,
                        source,
                    });
                }
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need);
                    let n = read_up_to(&mut self.file, buf)
                        .map_err(|e| RecordingError::io(&self.path, e))?;
                    self.reader.notify_read(n);
                    self.bytes_fed += n as u64;
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(source) => {
                            return Err(RecordingError::Damaged {
                                path: self.path.clone(),
                                offset: self.bytes_fed,
                                file_len: self.file_len,
                                messages_read: end.messages,
                                source,
                            });
                        }
                    };
                    use mcap::records::Record;
                    match record {
                        Record::Message { header, data } => {
                            let Some(channel) = self.channels.get(&header.channel_id) else {
                                return Err(RecordingError::UnknownChannel {
                                    path: self.path.clone(),
                                    channel_id: header.channel_id,
                                    log_time_ns: header.log_time,
                                });
                            };
                            end.messages += 1;
                            f(MessageRef {
                                channel,
                                sequence: header.sequence,
                                log_time_ns: header.log_time,
                                publish_time_ns: header.publish_time,
                                data: &data,
                            })?;
                        }
                        Record::Schema { header, data } => {
                            self.schemas.insert(
                                header.id,
                                (header.name, header.encoding, data.into_owned()),
                            );
                        }
                        Record::Channel(c) if !self.channels.contains_key(&c.id) => {
                            let (schema_name, schema_encoding, schema_data) =
                                self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                            self.channels.insert(
                                c.id,
                                ChannelInfo {
                                    id: c.id,
                                    topic: Topic::from_name(&c.topic),
                                    topic_name: c.topic,
                                    message_encoding: c.message_encoding,
                                    schema_id: c.schema_id,
                                    schema_name,
                                    schema_encoding,
                                    schema_data,
                                    metadata: c.metadata,
                                },
                            );
                        }
                        Record::Metadata(m) => self.metadata.push(m),
                        Record::Statistics(s) => end.statistics = Some(s),
                        Record::Footer(_) => end.complete = true,
                        _ => {}
                    }
                }
            }
        }
        Ok(end)
    }

    /// Decode every message of the recording's known topics (checking their schemas), in file
    /// order, optionally only `topics` and only log times in `[start_ns, end_ns)`.
    /// Damage stops the read; what came before is returned with it.
    pub fn read_messages(&mut self, filter: &ReadFilter) -> Partial<Vec<TimedMessage>> {
        let mut out = Vec::new();
        let path = self.path.clone();
        let result = self.for_each_message(|m| {
            let Some(topic) = m.channel.checked_topic(&path)? else {
                return Ok(());
            };
            if !filter.accepts(topic, m.log_time_ns) {
                return Ok(());
            }
            let message = AnyMessage::decode(topic, m.data, m.log_time_ns).map_err(|source| {
                RecordingError::Decode {
                    path: path.clone(),
                    topic: m.channel.topic_name.clone(),
                    sequence: m.sequence,
                    log_time_ns: m.log_time_ns,
                    source,
                }
            })?;
            out.push(TimedMessage {
                log_time_ns: m.log_time_ns,
                sequence: m.sequence,
                message,
            });
            Ok(())
        });
        if filter.sort_by_time {
            out.sort_by_key(|m| m.log_time_ns);
        }
        Partial {
            value: out,
            damage: result.err(),
        }
    }
}

/// Which messages [`RecordingReader::read_messages`] keeps.
#[derive(Debug, Clone, Default)]
pub struct ReadFilter {
    /// Only these topics (all when `None`).
    pub topics: Option<Vec<Topic>>,
    /// Log time at or after this (ns).
    pub start_ns: Option<u64>,
    /// Log time before this (ns).
    pub end_ns: Option<u64>,
    /// Return the messages stable-sorted by log time instead of in file order (file order is
    /// arrival order, which can differ by a few ms between devices).
    pub sort_by_time: bool,
}

impl ReadFilter {
    pub fn topics(topics: &[Topic]) -> Self {
        Self {
            topics: Some(topics.to_vec()),
            ..Default::default()
        }
    }

    fn accepts(&self, topic: Topic, t: u64) -> bool {
        self.topics.as_ref().is_none_or(|ts| ts.contains(&topic))
            && self.start_ns.is_none_or(|s| t >= s)
            && self.end_ns.is_none_or(|e| t < e)
    }
}

/// A decoded message with its MCAP log time and sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedMessage {
    pub log_time_ns: u64,
    pub sequence: u32,
    pub message: AnyMessage,
}

/// Every message of one type from `path`, in file order (stable-sorted by log time when
/// `sorted`). Damage stops the read and is returned beside what came before it.
pub fn read_topic<M: RosMessage>(path: impl AsRef<Path>, sorted: bool) -> Result<Partial<Vec<M>>> {
    let mut reader = RecordingReader::open(path)?;
    let path = reader.path().to_path_buf();
    let mut out: Vec<(u64, M)> = Vec::new();
    let result = reader.for_each_message(|m| {
        if m.channel.topic != Some(M::TOPIC) {
            return Ok(());
        }
        m.channel.checked_topic(&path)?;
        let msg = M::from_cdr(m.data, m.log_time_ns).map_err(|source| RecordingError::Decode {
            path: path.clone(),
            topic: m.channel.topic_name.clone(),
            sequence: m.sequence,
            log_time_ns: m.log_time_ns,
            source,
        })?;
        out.push((m.log_time_ns, msg));
        Ok(())
    });
    if sorted {
        out.sort_by_key(|(t, _)| *t);
    }
    Ok(Partial {
        value: out.into_iter().map(|(_, m)| m).collect(),
        damage: result.err(),
    })
}

/// Fill `buf` as far as the file allows (retrying short reads); returns the bytes read.
fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut total = 0;
    while total < buf.len() {
        let Some(rest) = buf.get_mut(total..) else {
            break;
        };
        match file.read(rest) {
            Ok(0) => break,
            Ok(n) => total += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(total)
}
